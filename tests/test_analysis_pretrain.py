"""``eco.analysis.pretrain``: the paper's pretraining selection (Appx. B) on hand-written trials."""

import json

import pytest
import yaml

from eco.analysis.pretrain import load_pretrain_sweep, main, select, selection_json
from eco.rundata import IterationRecord


def _validation(move: float, ret: float, upright: float, kept: bool = False) -> dict:
    v = {"episode_return": ret, "terms": {"move": move, "stand": ret - move}, "com_forward": move / 10.0,
         "upright_fraction": upright}
    return v | ({"kept": True} if kept else {})


def _trial(root, condition, seed, validations, stand=0.01, warm=None, iterations=4, extra_lines=()):
    """A pretraining run directory: config.yaml, history.jsonl (a validation every other iteration),
    warm_start.json when ``warm`` is given."""
    path = root / condition / f"seed-{seed}"
    path.mkdir(parents=True)
    path.joinpath("config.yaml").write_text(yaml.safe_dump({
        "iterations": iterations, "reward": {"move": 1.0, "stand": stand},
        "validation": {"min_upright_fraction": 0.8}}))
    lines = []
    for i in range(1, iterations + 1):
        v = validations.get(i)
        lines.append(IterationRecord.new(iteration=i, generation=i - 1, validation=v, cpu_seconds=60.0 * i).to_json_line())
    path.joinpath("history.jsonl").write_text("\n".join([*lines, *extra_lines]) + "\n")
    if warm is not None:
        path.joinpath("warm_start.json").write_text(json.dumps({"validation": warm}))
    return path


def test_the_stable_condition_of_the_highest_move_term_is_selected(tmp_path):
    # "fast" moves most but its kept expert of seed 1 falls (upright 50%); "steady" is upright in both seeds
    _trial(tmp_path, "fast", 0, {2: _validation(9.0, 9.5, 0.9, kept=True), 4: _validation(3.0, 3.1, 0.9)}, stand=0.02)
    _trial(tmp_path, "fast", 1, {2: _validation(8.0, 8.4, 0.5, kept=True)}, stand=0.02)
    _trial(tmp_path, "steady", 0, {2: _validation(2.0, 2.5, 0.95, kept=True), 4: _validation(4.0, 4.4, 0.85, kept=True)})
    _trial(tmp_path, "steady", 1, {4: _validation(5.0, 5.2, 0.9, kept=True)})
    _trial(tmp_path, "slow", 0, {2: _validation(1.0, 99.0, 1.0, kept=True)}, stand=0.005)
    trials, notes = load_pretrain_sweep(tmp_path)
    assert notes == [] and [t.condition for t in trials] == ["fast", "fast", "slow", "steady", "steady"]
    selection = select(trials)
    # reward weights differ, so the move term scores (slow's return of 99 is mostly its stand term)
    assert selection.by == "move"
    assert selection.selected == "steady" and selection.selected_stable
    assert [c.name for c in selection.conditions] == ["steady", "slow", "fast"]
    steady = selection.conditions[0]
    # the kept validation is the last one marked kept: iteration 4 in seed 0
    assert steady.scores == [4.0, 5.0] and steady.score == pytest.approx(4.5)
    assert steady.com_forward == pytest.approx(0.45) and steady.upright_fraction == pytest.approx(0.875)
    assert selection.conditions[-1].score == pytest.approx(8.5) and not selection.conditions[-1].stable
    data = selection_json(selection)
    assert data["conditions"][0]["trials"][0]["kept_iteration"] == 4
    assert data["conditions"][0]["trials"][0]["validation_returns"] == [[2, 2.5], [4, 4.4]]


def test_equal_weights_score_by_return_and_the_warm_start_counts_as_iteration_0(tmp_path):
    _trial(tmp_path, "a", 0, {2: _validation(1.0, 3.0, 0.9)}, warm=_validation(1.5, 6.0, 0.9, kept=True))
    _trial(tmp_path, "b", 0, {2: _validation(2.0, 4.0, 0.9, kept=True)})
    trials, _ = load_pretrain_sweep(tmp_path)
    a = trials[0]
    assert a.kept[0] == 0 and a.validations[0][0] == 0 and a.last[0] == 2
    selection = select(trials)
    assert selection.by == "return" and selection.selected == "a"
    assert select(trials, by="move").selected == "b"
    with pytest.raises(ValueError, match="by must be one of"):
        select(trials, by="fitness")


def test_no_stable_condition_is_said_and_damage_becomes_a_note(tmp_path):
    _trial(tmp_path, "tumbler", 0, {2: _validation(5.0, 5.0, 0.1, kept=True)}, extra_lines=["{not json"])
    _trial(tmp_path, "nothing-kept", 0, {})
    (tmp_path / "broken" / "seed-0").mkdir(parents=True)
    (tmp_path / "broken" / "seed-0" / "config.yaml").write_text("a: [unclosed")
    trials, notes = load_pretrain_sweep(tmp_path)
    assert [t.condition for t in trials] == ["nothing-kept", "tumbler"]
    assert any("line 5 is not JSON" in n for n in notes) and any("broken/seed-0" in n for n in notes)
    selection = select(trials, notes=notes)
    assert selection.selected == "tumbler" and not selection.selected_stable
    assert selection.conditions[-1].name == "nothing-kept" and selection.conditions[-1].score is None


def test_the_command_writes_the_table_and_refuses_a_non_sweep(tmp_path, capsys):
    _trial(tmp_path / "sweep", "steady", 0, {2: _validation(2.0, 2.5, 0.95, kept=True)})
    _trial(tmp_path / "sweep", "fall", 0, {2: _validation(3.0, 3.5, 0.2, kept=True)}, stand=0.02)
    out, data = tmp_path / "report" / "select.md", tmp_path / "select.json"
    assert main([str(tmp_path / "sweep"), "--out", str(out), "--json", str(data), "--title", "rewards"]) == 0
    text = out.read_text()
    assert text.startswith("## rewards") and "Selected: **steady**" in text
    assert text.index("| steady | yes |") < text.index("| fall | no |")
    assert json.loads(data.read_text())["selected"] == "steady"
    capsys.readouterr()
    assert main([str(tmp_path / "missing")]) == 2
    assert "is not a directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 2
    assert "holds no pretraining trial" in capsys.readouterr().err


def test_the_compact_copy_reads_back_as_the_sweep_without_its_weights(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    trial = _trial(sweep, "steady", 0, {2: _validation(2.0, 2.5, 0.95, kept=True)}, warm=_validation(1.0, 1.5, 0.9))
    (trial / "expert.pt").write_bytes(b"weights")
    (trial / "checkpoints").mkdir()
    (trial / "checkpoints" / "latest.pt").write_bytes(b"state")
    (sweep / "sweep.yaml").write_text("program: pretrain\n")
    copy = tmp_path / "copy"
    assert main([str(sweep), "--copy-to", str(copy)]) == 0
    assert "copied" in capsys.readouterr().out
    assert sorted(p.relative_to(copy).as_posix() for p in copy.rglob("*") if p.is_file()) == [
        "steady/seed-0/config.yaml", "steady/seed-0/history.jsonl", "steady/seed-0/warm_start.json", "sweep.yaml"]
    original, copied = (selection_json(select(load_pretrain_sweep(p)[0])) for p in (sweep, copy))
    assert copied == original
    assert main([str(sweep), "--copy-to", str(sweep / "inside")]) == 2
    assert "must lie outside the sweep" in capsys.readouterr().err
