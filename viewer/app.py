"""The viser web viewer of a run directory: ``python -m eco.view RUN_DIR [--port 8080] [--host 127.0.0.1]``.

The page shows one generation's population at a time (slider): each design as voxel surface meshes
(one per bone, soft tissue translucent), its joints as hinge axes, a label with its fitness or the
reason it is invalid, and an inset bar chart of its expert routing weights; the panel has the
selected design's fitness, routing weights and genotype bars (every 16th latent element), playback
of the generation's recorded best rollout, and curves across generations (best and mean fitness,
per-expert usage, effective limb count, mass bias). A live mode polls the run directory and follows
a run that is still being written.

Reads run directories only (eco.run.rundir, eco.morph); viser is imported when a server starts.
"""

from __future__ import annotations

import html
import math
import threading
from typing import Any

import numpy as np

from eco.viewer import charts
from eco.viewer.mesh import SOFT_COLOR, SOFT_OPACITY, Deformer, bone_color, label_meshes, part_meshes, spec_meshes
from eco.viewer.rundata import Generation, RunView

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
INVALID_COLOR = (170, 170, 170)


def _box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8 B, 3) and faces (12 B, 3) of axis-aligned boxes ``lo``/``hi`` (B, 3)."""
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64)
    faces = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                      [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    verts = lo[:, None, :] + corners[None] * (hi - lo)[:, None, :]
    tris = faces[None] + 8 * np.arange(len(lo))[:, None, None]
    return verts.reshape(-1, 3).astype(np.float32), tris.reshape(-1, 3).astype(np.uint32)


def population_layout(count: int, cell: float) -> np.ndarray:
    """Cell centres (count, 3) on a near-square grid in the x-y plane, row by row (design order)."""
    cols = max(1, math.ceil(math.sqrt(count)))
    i = np.arange(count)
    return np.stack([(i % cols) * cell, -(i // cols) * cell, np.zeros(count)], axis=1)


class RunViewer:
    """The page of one run directory on a viser server (thread-safe updates under one lock)."""

    def __init__(self, view: RunView, server, *, poll_seconds: float = 1.0, max_designs: int = 256,
                 generation: int | None = None):
        self.view = view
        self.server = server
        self.poll_seconds = poll_seconds
        self.max_designs = max_designs
        self.lock = threading.RLock()
        self.stop_event = threading.Event()
        self.generation: Generation | None = None
        self.selected = 0
        self.summary: dict[str, Any] = {"designs": 0, "valid": 0, "meshes": 0, "generation": None}
        self._play_frame = 0
        self._rollout = None
        self._playback = []
        self._build_gui()
        start = generation if generation is not None and generation in view.generations else None
        self._update_run(initial_generation=start)
        self._threads = [threading.Thread(target=self._poll_loop, daemon=True, name="eco-view-poll"),
                         threading.Thread(target=self._play_loop, daemon=True, name="eco-view-play")]
        for t in self._threads:
            t.start()

    # ---- GUI ---------------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui, scene = self.server.gui, self.server.scene
        scene.set_up_direction("+z")
        scene.configure_environment_map("studio", environment_intensity=0.35)
        scene.add_light_directional("/light", intensity=2.5, wxyz=(0.88, 0.28, -0.36, 0.0), cast_shadow=False)
        self.server.gui.configure_theme(control_width="large", show_logo=False)
        gui.add_markdown(f"**eco run** `{html.escape(self.view.path.name)}`")
        self.status_html = gui.add_html(self._status_html())
        with gui.add_folder("Population"):
            self.gen_slider = gui.add_slider("Generation", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.follow = gui.add_checkbox("Follow live run", initial_value=self.view.running,
                                           hint="Jump to each new generation as the run writes it")
            self.population_html = gui.add_html('<div id="eco-population" data-designs="0">No generation yet.</div>')
            self.design_slider = gui.add_slider("Design", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.design_html = gui.add_html("")
            self.download = gui.add_button("Download USD of this design", icon=None,
                                           hint="UsdPhysics rigid bodies and revolute joints (python -m eco.export)")
        with gui.add_folder("Best rollout"):
            self.play = gui.add_checkbox("Play", initial_value=True)
            self.frame_slider = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.rollout_html = gui.add_html("")
        with gui.add_folder("Across generations"):
            self.fitness_plot = None
            self.morph_plot = None
            self.usage_html = gui.add_html("")
        self.download.on_click(self._download)
        self.gen_slider.on_update(lambda _: self._show_generation(int(self.gen_slider.value)))
        self.design_slider.on_update(lambda _: self._select(int(self.design_slider.value)))
        self.frame_slider.on_update(lambda _: self._show_frame(int(self.frame_slider.value)) if not self.play.value else None)

    def _status_html(self) -> str:
        notes = self.view.notes()
        status = self.view.status.get("status", "unknown")
        color = {"finished": "#2ca02c", "running": "#1f77b4"}.get(status, "#d62728")
        items = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
        extra = f'<ul style="margin:2px 0 0 14px;padding:0">{items}</ul>' if items else ""
        return (f'<div id="eco-status" data-status="{html.escape(str(status))}" data-notes="{len(notes)}" '
                f'style="font-size:12px">Status: <b style="color:{color}">{html.escape(str(status))}</b>, '
                f'{len(self.view.generations)} generations, grid {self.view.grid}&sup3;, '
                f'voxel {self.view.voxel_size * 1000:.1f} mm{extra}</div>')

    # ---- run updates (initial and from the poll thread) --------------------------------------------------
    def _update_run(self, initial_generation: int | None = None) -> None:
        with self.lock:
            gens = self.view.generations
            self.status_html.content = self._status_html()
            self._update_curves()
            if not gens:
                self.gen_slider.disabled = True
                return
            first, last = gens[0], gens[-1]
            self.gen_slider.min = first
            self.gen_slider.max = max(last, first + 1)
            self.gen_slider.disabled = len(gens) < 2
            current = self.generation.number if self.generation is not None else None
            if initial_generation is not None:
                target = initial_generation
            elif current is None or (self.follow.value and current != last):
                target = last
            else:
                target = current
            if target != current:
                if int(self.gen_slider.value) != target:
                    self.gen_slider.value = target  # on_update shows it
                else:
                    self._show_generation(target)
            elif self.generation is not None and self.view.generation(current) is not self.generation:
                self._show_generation(current)  # the file changed under us

    def _poll_loop(self) -> None:
        while not self.stop_event.wait(self.poll_seconds):
            try:
                if self.view.refresh():
                    self._update_run()
                else:  # notes depend on time too (a stale run)
                    content = self._status_html()
                    if content != self.status_html.content:
                        self.status_html.content = content
            except Exception as err:  # never let the page die; say what happened
                self.status_html.content = f'<div id="eco-status" data-status="error">Cannot read the run: {html.escape(str(err))}</div>'

    def close(self) -> None:
        self.stop_event.set()
        for t in self._threads:
            t.join(timeout=5)

    # ---- one generation -----------------------------------------------------------------------------------
    def _show_generation(self, number: int) -> None:
        with self.lock:
            if number not in self.view.generations:
                return
            gen = self.view.generation(number)
            scene = self.server.scene
            try:
                scene.remove_by_name("/population")
            except Exception:
                pass
            if gen is None:
                self.generation = None
                self.population_html.content = (f'<div id="eco-population" data-designs="0" data-generation="{number}">'
                                                f'Generation {number} cannot be read (see the notes above).</div>')
                self.status_html.content = self._status_html()
                return
            self.generation = gen
            shown = min(gen.size, self.max_designs)
            cell = self._cell_size(gen, shown)
            centres = population_layout(shown, cell)
            ranking = gen.ranking()
            rank = {i: r for r, i in enumerate(ranking)}
            specs = gen.specs()
            scene.add_frame("/population", show_axes=False)
            lo = centres.min(axis=0) - np.array([2.5 * cell, 0.5 * cell, 0.0])
            hi = centres.max(axis=0) + np.array([0.5 * cell, 0.5 * cell, 0.0])
            scene.add_grid("/population/ground", width=float(hi[0] - lo[0]), height=float(hi[1] - lo[1]),
                           plane="xy", position=tuple((lo + hi) / 2 - np.array([0, 0, 1e-3])),
                           cell_size=float(cell / 4), section_size=float(cell), cell_color=(215, 215, 215),
                           section_color=(170, 170, 170), shadow_opacity=0.0)
            self._centres, self._cell = centres, cell
            meshes = 0
            for i in range(shown):
                meshes += self._add_design(gen, i, specs[i], centres[i], cell, rank.get(i))
            self.summary = {"designs": shown, "valid": int(sum(bool(s) for s in specs[:shown])), "meshes": meshes,
                            "generation": number, "population": gen.size}
            more = f" (first {shown} shown)" if shown < gen.size else ""
            best = f"{gen.fitness[ranking[0]]:.4f}" if ranking else "n/a"
            self.population_html.content = (
                f'<div id="eco-population" data-designs="{shown}" data-valid="{self.summary["valid"]}" '
                f'data-generation="{number}" data-meshes="{meshes}" style="font-size:12px">'
                f'Generation {number}: <b>{gen.size} designs</b>{more}, {self.summary["valid"]} valid, '
                f'best fitness {best}. Click a design to select it.</div>')
            self.design_slider.max = max(shown - 1, 1)
            self.design_slider.disabled = shown < 2
            self._select(min(self.selected, shown - 1), force=True)
            self._load_rollout(number)
            if self.server.initial_camera is not None and not getattr(self, "_camera_set", False):
                lo = centres.min(axis=0) - np.array([2.0 * cell, 0.0, 0.0])  # the rollout stands left
                hi = centres.max(axis=0) + np.array([0.0, 0.0, 0.5 * cell])
                extent = hi - lo + cell
                middle = (hi + lo) / 2 + np.array([0.12 * extent[0], 0.0, 0.0])  # the panel covers the right
                self.server.initial_camera.look_at = tuple(middle)
                self.server.initial_camera.position = tuple(middle + np.array([0.0, -0.42, 0.72]) * max(extent[:2]))
                self._camera_set = True

    def _cell_size(self, gen: Generation, shown: int) -> float:
        """Spacing of the population grid [m]: the largest body's footprint plus room for the insets."""
        a = self.view.voxel_size
        occupied = gen.arrays["labels"][:shown] > 0
        extent = 0
        for axis in ((2, 3), (1, 3)):  # x extent, y extent
            ever = occupied.any(axis=axis)  # (n, G)
            rows = [np.flatnonzero(e) for e in ever]
            extent = max([extent] + [int(r[-1] - r[0] + 1) for r in rows if len(r)])
        return max(extent, 4) * a * 1.6

    def _add_design(self, gen: Generation, i: int, spec, centre: np.ndarray, cell: float, rank: int | None) -> int:
        """Meshes, joint axes, routing inset and label of design ``i``; returns the number of meshes."""
        scene = self.server.scene
        a = self.view.voxel_size
        g = gen.grid
        labels = gen.arrays["labels"][i]
        occupied = np.argwhere(labels > 0)
        if len(occupied):  # the body's footprint centred in its cell, standing on the ground
            lo, hi = occupied.min(axis=0), occupied.max(axis=0) + 1
            origin = centre - np.array([(lo[0] + hi[0]) / 2 * a, (lo[1] + hi[1]) / 2 * a, lo[2] * a])
        else:
            origin = centre - np.array([g * a / 2, g * a / 2, 0.0])
        node = f"/population/design_{i}"
        scene.add_frame(node, show_axes=False, position=tuple(origin))
        parts = spec_meshes(spec) if spec else label_meshes(labels, a)
        for part in parts:
            if spec:
                color = SOFT_COLOR if part.bone < 0 else bone_color(part.bone)
                opacity = SOFT_OPACITY if part.bone < 0 else None
            else:
                color, opacity = INVALID_COLOR, 0.25
            handle = scene.add_mesh_simple(f"{node}/{part.name}", part.vertices, part.faces, color=color,
                                           opacity=opacity, flat_shading=True, side="double" if opacity else "front",
                                           cast_shadow=False, receive_shadow=False)
            handle.on_click(lambda _e, i=i: self._click(i))
        if spec and spec.joint_count:
            half = spec.joint_axis * (3 * a)
            seg = np.stack([spec.joint_anchor - half, spec.joint_anchor + half], axis=1).astype(np.float32)
            scene.add_line_segments(f"{node}/joints", seg, colors=(20, 20, 20), thickness=3.0, thickness_units="screen")
        # routing inset: bars on the back edge of the cell, as in the paper's Fig. 3
        w = gen.routing[i] if gen.routing is not None else None
        if w is not None:
            k = len(w)
            corner = centre - origin + np.array([-0.45 * cell, 0.38 * cell, 0.0])  # back-left of the cell
            width = cell * 0.3 / k
            x0 = np.arange(k) * width * 1.25
            lo = np.stack([x0, np.zeros(k), np.zeros(k)], axis=1) + corner
            hi = lo + np.stack([np.full(k, width), np.full(k, width * 0.3), np.maximum(w, 0.01) * cell * 0.35], axis=1)
            verts, faces = _box_mesh(lo, hi)
            scene.add_mesh_simple(f"{node}/routing", verts, faces, color=(31, 119, 180), cast_shadow=False,
                                  receive_shadow=False)
        f = gen.fitness[i]
        if spec and np.isfinite(f):
            text = f"#{i}  {f:.3f}" + (f"  (rank {rank})" if rank is not None else "")
        else:
            reason = gen.reason[i] or (spec.reason.value if not spec else "no fitness")
            text = f"#{i} invalid" + ("" if len(reason) > 14 else f": {reason}")
        scene.add_label(f"{node}/label", text, position=tuple(centre - origin + np.array([-0.45 * cell, -0.42 * cell, 0.0])),
                        font_screen_scale=0.7)
        return len(parts) + (w is not None)

    def _outline(self, i: int) -> None:
        """A square on the ground around the selected design."""
        c, h = self._centres[i], self._cell * 0.48
        corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) + c[:2]
        ring = np.concatenate([corners, np.full((4, 1), 2e-3)], axis=1)
        seg = np.stack([ring, np.roll(ring, -1, axis=0)], axis=1).astype(np.float32)
        self.server.scene.add_line_segments("/population/selected", seg, colors=(214, 39, 40), thickness=3.0,
                                            thickness_units="screen")

    def usd_bytes(self, i: int) -> tuple[str, bytes] | None:
        """The selected design as a USD file (animated when it is the generation's recorded rollout)."""
        import tempfile

        from eco.viewer.usd import design_to_usd

        gen = self.generation
        if gen is None or not 0 <= i < gen.size or not gen.specs()[i]:
            return None
        rollout = self._rollout if self._rollout is not None and int(self._rollout.get("index", -1)) == i else None
        name = f"{self.view.path.name}_gen{gen.number}_design{i}.usda"
        with tempfile.TemporaryDirectory(prefix="eco-view-") as tmp:
            path = design_to_usd(gen.specs()[i], f"{tmp}/{name}", rollout)
            return name, path.read_bytes()

    def _download(self, event) -> None:
        result = self.usd_bytes(self.selected)
        if result is None:
            if event.client is not None:
                event.client.add_notification("No USD", "The selected design is invalid: it has no skeleton to export.",
                                              auto_close_seconds=4.0)
            return
        if event.client is not None:
            event.client.send_file_download(*result)

    def _click(self, i: int) -> None:
        self.design_slider.value = i

    def _select(self, i: int, force: bool = False) -> None:
        with self.lock:
            gen = self.generation
            if gen is None or i < 0 or i >= gen.size:
                return
            self.selected = i
            self._outline(i)
            spec = gen.specs()[i]
            self.download.disabled = not spec
            f = gen.fitness[i]
            rank = gen.rank_of(i)
            if spec:
                valid = f"valid: {spec.bone_count} bones, {spec.joint_count} joints, {spec.voxel_count} voxels"
            else:
                valid = f"<b>invalid</b>: {html.escape(gen.reason[i] or spec.reason.value)}"
            elite = " (elite)" if gen.is_elite[i] else ""
            metrics = ""
            for key, name in (("effective_limb_count", "effective limb count"), ("mass_bias", "mass bias")):
                if key in gen.arrays and np.isfinite(gen.arrays[key][i]):
                    metrics += f", {name} {float(gen.arrays[key][i]):.2f}"
            fit = f"{f:.4f}" if np.isfinite(f) else "n/a"
            rank_text = f", rank {rank}" if rank is not None else ""
            routing = gen.routing[i] if gen.routing is not None else None
            latent = gen.latents[i] if gen.latents is not None else None
            self.design_html.content = (
                f'<div id="eco-design" data-index="{i}" style="font-size:12px">Design #{i}{elite}: fitness <b>{fit}</b>'
                f'{rank_text}; {valid}{metrics}</div>'
                + charts.routing_chart(routing) + charts.genotype_chart(latent))

    # ---- curves across generations ------------------------------------------------------------------------
    def _update_curves(self) -> None:
        import viser.uplot as uplot

        hist = sorted(self.view.history, key=lambda r: r.get("generation", 0))
        gens = np.array([float(r.get("generation", n)) for n, r in enumerate(hist)])

        def col(key):
            return np.array([np.nan if r.get(key) is None else float(r[key]) for r in hist])

        gui = self.server.gui
        with self.lock:
            for name in ("fitness_plot", "morph_plot"):
                old = getattr(self, name)
                if old is not None:
                    old.remove()
                setattr(self, name, None)
            if len(hist) >= 1:
                x = gens if len(gens) > 1 else np.array([gens[0], gens[0] + 1])
                pad = (lambda v: v if len(gens) > 1 else np.array([v[0], np.nan]))
                folder_order = self.usage_html.order
                self.fitness_plot = gui.add_uplot(
                    (x, pad(col("best_fitness")), pad(col("mean_fitness"))),
                    (uplot.Series(label="generation"), uplot.Series(label="best", stroke="#d62728", width=2),
                     uplot.Series(label="mean", stroke="#1f77b4", width=2)),
                    title="Fitness", aspect=1.6, order=folder_order - 0.2)
                self.morph_plot = gui.add_uplot(
                    (x, pad(col("effective_limb_count")), pad(col("mass_bias"))),
                    (uplot.Series(label="generation"), uplot.Series(label="eff. limbs", stroke="#2ca02c", width=2),
                     uplot.Series(label="mass bias", stroke="#9467bd", width=2, scale="bias")),
                    title="Effective limb count and mass bias", aspect=1.6, order=folder_order - 0.1)
            usage = [list(r.get("expert_usage") or []) for r in hist]
            self.usage_html.content = charts.usage_chart([int(g) for g in gens], usage)

    # ---- rollout playback ---------------------------------------------------------------------------------
    def _load_rollout(self, number: int) -> None:
        scene = self.server.scene
        try:
            scene.remove_by_name("/rollout")
        except Exception:
            pass
        self._playback = []
        rollout = self.view.rollout(number)
        self._rollout = None
        if rollout is None:
            self.rollout_html.content = (f'<div id="eco-rollout" data-frames="0" style="font-size:12px">'
                                         f'No recorded rollout for generation {number}.</div>')
            self.frame_slider.disabled = True
            return
        frames = int(rollout["com"].shape[0])
        coords = np.asarray(rollout["voxel_coords"], dtype=np.int64)
        index = int(rollout.get("index", -1))
        gen = self.generation
        grid = gen.grid if gen is not None else int(coords.max()) + 1
        spec = gen.specs()[index] if gen is not None and 0 <= index < gen.size else None
        if spec and spec.voxel_count == len(coords) and np.array_equal(spec.voxel_coords, coords):
            bone = spec.voxel_bone  # the population's bone colours
        else:  # fall back to the recorded labels (bone label - 2)
            labels = np.asarray(rollout["labels"]).astype(np.int32)
            bone = np.where(labels >= 2, labels - 2, -1)
        a = self.view.voxel_size
        cell = getattr(self, "_cell", grid * a * 1.35)
        com = np.asarray(rollout["com"], dtype=np.float64)
        base = np.array([-2.0 * cell, 0.0, 0.0]) - np.array([com[0, 0], com[0, 1], 0.0])
        scene.add_frame("/rollout", show_axes=False, position=tuple(base))
        self._rollout = rollout
        rest = self._frame_points(0)
        for part in part_meshes(coords, bone, grid, a):
            mine = bone == part.bone
            deform = Deformer(part.corner_index, coords, grid, a, only=None if part.bone < 0 else mine)
            opacity = SOFT_OPACITY if part.bone < 0 else None
            handle = scene.add_mesh_simple(f"/rollout/{part.name}", deform(rest), part.faces, color=part.color,
                                           opacity=opacity, flat_shading=True, side="double" if opacity else "front",
                                           cast_shadow=False, receive_shadow=False)
            self._playback.append((handle, deform))
        dt = float(rollout.get("frame_dt", 0.1))
        self.frame_slider.max = max(frames - 1, 1)
        self.frame_slider.disabled = False
        self._play_frame = 0
        self.rollout_html.content = (f'<div id="eco-rollout" data-frames="{frames}" data-index="{index}" '
                                     f'data-meshes="{len(self._playback)}" style="font-size:12px">'
                                     f'Best design #{index} of generation {number}: {frames} frames, '
                                     f'{frames * dt:.1f} s (shown left of the population).</div>')

    def _frame_points(self, f: int) -> np.ndarray:
        r = self._rollout
        return np.asarray(r["com"][f], dtype=np.float64)[None] + np.asarray(r["offset"][f], dtype=np.float64)

    def _show_frame(self, f: int) -> None:
        with self.lock:
            if self._rollout is None or not self._playback:
                return
            f = int(np.clip(f, 0, self._rollout["com"].shape[0] - 1))
            x = self._frame_points(f)
            for handle, deform in self._playback:
                handle.vertices = deform(x)
            self._play_frame = f

    def _play_loop(self) -> None:
        while not self.stop_event.is_set():
            r = self._rollout
            dt = float(r.get("frame_dt", 0.1)) if r is not None else 0.2
            if self.stop_event.wait(max(dt, 0.03)):
                return
            if r is None or not self.play.value:
                continue
            try:
                f = (self._play_frame + 1) % int(r["com"].shape[0])
                self._show_frame(f)
                self.frame_slider.value = f
            except Exception:
                continue


def serve(run_dir: str, host: str = "127.0.0.1", port: int = 8080, *, poll_seconds: float = 1.0,
          generation: int | None = None, max_designs: int = 256):
    """Start a viser server for a run directory; returns (server, viewer). Raises RunDirectoryError.

    Bound beyond loopback, ``viewer.token`` is the token the page URL must carry (``?token=``)."""
    view = RunView(run_dir)  # refuse a non-run directory before opening a port
    from eco.viewer.guard import guarded_server

    # same-origin websockets only, a token beyond loopback, value-only GUI updates (eco.viewer.guard)
    server, token = guarded_server(host, port, label=f"eco {view.path.name}", verbose=False)
    viewer = RunViewer(view, server, poll_seconds=poll_seconds, generation=generation, max_designs=max_designs)
    viewer.token = token
    return server, viewer
