"""``eco bench policy``: its figures, its variants' names and its refusals (CPU, the smallest sizes)."""

import json

import pytest

from eco.policy import bench


def test_policy_bench_prints_one_figure_per_variant_and_a_profile(capsys):
    assert bench.main(["--experts", "1", "--pooling", "sparse,unet", "--grid", "4", "--robots", "2",
                       "--voxels", "40", "--repeats", "1", "--unet-dtype", "float32,bfloat16", "--profile", "3"]) == 0
    out = capsys.readouterr().out
    figures = json.loads(out.strip().splitlines()[-1])
    assert set(figures) == {"sparse_k1", "unet4_k1", "unet4_bf16_k1"}
    for f in figures.values():
        assert f["forward_ms"] > 0 and f["forward_backward_ms"] > 0
    assert out.count("Self CPU time total") == 3  # one profile table per variant


@pytest.mark.parametrize("flag, value", [("--unet-dtype", "float16"), ("--profile", "-1"), ("--pooling", "dense")])
def test_policy_bench_refuses_a_bad_option_in_one_line(flag, value, capsys):
    with pytest.raises(SystemExit) as exit_:
        bench.main([flag, value])
    assert exit_.value.code == 2
    assert value in capsys.readouterr().err
