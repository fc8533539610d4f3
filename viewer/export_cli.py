"""``eco export RUN_DIR --generation N --rank R --out FILE.{usd,usda,usdc,glb,obj,stl} [--animate]``
(also ``python -m eco.export``): one design of a run as a USD stage (physics and animation) or, through
trimesh, as a glTF binary, OBJ or STL mesh file (``eco.viewer.mesh_export``)."""

from __future__ import annotations

from pathlib import Path

from eco.viewer.rundata import RunView

#: ``--format`` -> the suffixes its output file may have.
FORMATS = {"usd": (".usd", ".usda", ".usdc"), "glb": (".glb",), "obj": (".obj",), "stl": (".stl",)}


def format_of(out: str, given: str | None) -> str:
    """The export format: ``given`` (checked against the suffix of ``out``), else the suffix's."""
    suffix = Path(out).suffix.lower()
    by_suffix = next((name for name, suffixes in FORMATS.items() if suffix in suffixes), None)
    if given is not None:
        if suffix not in FORMATS[given]:
            raise ValueError(f"--format {given} writes {' or '.join(FORMATS[given])} files, but --out is {out}")
        return given
    if by_suffix is None:
        raise ValueError(f"--out {out}: the suffix must be one of {', '.join(s for v in FORMATS.values() for s in v)} "
                         "(or give --format)")
    return by_suffix


def check_out(out: str | Path) -> None:
    """Refuse an output path that cannot be written, before any work (ValueError saying why): a
    folder, a path under a file, or a folder that does not take a new file (read-only, /proc)."""
    import os
    import tempfile

    path = Path(out)
    if path.is_dir():
        raise ValueError(f"--out {out} is a folder; name the file to write (e.g. {path / 'design'}{path.suffix or '.usd'})")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent  # the folders up to --out are made; the nearest existing one must take files
    if not folder.is_dir():
        raise ValueError(f"--out {out}: {folder} is a file, not a folder; choose another path")
    try:
        fd, probe = tempfile.mkstemp(prefix=".eco-export-", dir=folder)
    except OSError as err:
        raise ValueError(f"--out {out}: cannot write a file in {folder} ({err.strerror or err}); choose another path") from None
    os.close(fd)
    os.unlink(probe)


def export_design(run_dir: str, generation: int | None, rank: int, out: str, animate: bool = False,
                  collision: bool = True, fmt: str | None = None) -> str:
    """Export one design of a run (USD, or a glb/obj/stl mesh file); returns a one-line summary.
    Raises ValueError / RunDirectoryError (damaged files included: the message names the file)."""
    from eco.viewer.usd import design_to_usd

    fmt = format_of(out, fmt)
    check_out(out)
    if animate and fmt != "usd":
        raise ValueError(f"--animate needs a USD file (--format usd); {fmt} files hold the design at rest")
    view = RunView(run_dir)
    if not view.generations:
        raise ValueError(f"{run_dir} holds no generation yet")
    number = view.generations[-1] if generation is None else generation
    if number not in view.generations:
        raise ValueError(f"generation {number} is not on disk; generations available: {view.generations[0]}..{view.generations[-1]}")
    gen = view.generation(number)
    if gen is None:
        raise ValueError("; ".join(view.notes()[-1:]) or f"generation {number} cannot be read")
    ranking = gen.ranking()
    if not ranking:
        raise ValueError(f"generation {number} has no valid design with a finite fitness")
    if not 0 <= rank < len(ranking):
        raise ValueError(f"--rank {rank} is out of range: generation {number} has {len(ranking)} valid designs (ranks 0..{len(ranking) - 1})")
    index = ranking[rank]
    spec = gen.specs()[index]
    if not spec:
        raise ValueError(f"design {index} of generation {number} does not compile ({spec.reason.value}: {spec.detail})")
    rollout = None
    if animate:
        rollout = view.rollout(number)
        if rollout is None:
            why = [n for n in view.notes() if n.startswith(f"rollout of generation {number}:")]
            raise ValueError(why[0] if why else f"--animate: generation {number} has no recorded rollout ({view.dir.rollout_path(number)})")
        recorded = int(rollout.get("index", -1))
        if recorded != index:
            r = gen.rank_of(recorded)
            raise ValueError(f"--animate: the run recorded a rollout only of design {recorded} of generation {number}"
                             f" (rank {r}); export that one with --rank {r}, or leave out --animate")
    if fmt == "usd":
        path = design_to_usd(spec, out, rollout, collision=collision)
    else:
        from eco.viewer.mesh_export import design_to_mesh_file

        path = design_to_mesh_file(spec, out)
    frames = f", {len(rollout['com'])} animated frames" if rollout is not None else ""
    return (f"wrote {path}: generation {number}, rank {rank} (design {index}, fitness {gen.fitness[index]:.4f}), "
            f"{spec.bone_count} bones, {spec.joint_count} revolute joints{frames}")


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("export", (__doc__ or "").split("\n\n")[0].replace("``", ""))
    parser.add_argument("run_dir", help="run directory written by eco run")
    parser.add_argument("--generation", type=int, default=None, help="generation number (None: the last on disk)")
    parser.add_argument("--rank", type=int, default=0, help="rank by fitness among valid designs (0 = best)")
    parser.add_argument("--out", required=True, help="output file (.usd/.usda/.usdc, .glb, .obj or .stl)")
    parser.add_argument("--format", choices=sorted(FORMATS), default=None,
                        help="usd (rigid bodies, joints, materials; --animate), glb, obj or stl (meshes through "
                             "trimesh); None: from the suffix of --out")
    parser.add_argument("--animate", action="store_true", help="add the generation's recorded rollout as time samples (usd)")
    parser.add_argument("--no-collision", action="store_true", help="leave out collision shapes on the bone meshes (usd)")
    args = parser.parse_args(argv)
    try:
        format_of(args.out, args.format)
    except ValueError as err:
        parser.error(str(err))

    def body() -> int:
        print(export_design(args.run_dir, args.generation, args.rank, args.out, args.animate, not args.no_collision,
                            args.format))
        return 0

    return cli.guarded("export", body)
