"""Expert files (``GraphTransformerExpert.save``, a pretraining run's ``expert.pt``, what
``demo.pretrained_expert`` names) are ``eco.statefile``s: opening one unpickles nothing. An older
torch file is refused with the command that converts it, and that conversion is exact."""

from __future__ import annotations

import io
import pickle

import pytest
import torch

from eco import statefile
from eco.policy import GraphTransformerExpert, MixturePolicy, PolicyConfig
from eco.policy.expert import EXPERT_FILE_FORMAT, read_expert_file
from eco.run.upgrade import main as upgrade_main

torch.set_num_threads(1)


def _expert(seed: int = 3) -> GraphTransformerExpert:
    torch.manual_seed(seed)
    return GraphTransformerExpert(PolicyConfig.tiny(expert_count=1, latent_dim=4).expert)


def _same(a: GraphTransformerExpert, b: GraphTransformerExpert) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_an_expert_file_is_a_state_file_read_without_torch_load(tmp_path, monkeypatch):
    expert = _expert()
    path = tmp_path / "expert.pt"
    expert.save(path)
    raw = path.read_bytes()
    assert raw.startswith(statefile.MAGIC) and b"PK\x03\x04" not in raw[:64]
    header = statefile.loads(raw, EXPERT_FILE_FORMAT)
    assert header["kind"] == "eco.policy.expert" and set(header) == {"kind", "config", "state_dict"}

    def no_unpickling(*args, **kwargs):
        raise AssertionError("an expert file was unpickled")

    monkeypatch.setattr(torch, "load", no_unpickling)
    monkeypatch.setattr(pickle, "load", no_unpickling)
    monkeypatch.setattr(pickle, "loads", no_unpickling)
    loaded = GraphTransformerExpert.load(path)
    assert loaded.config == expert.config and _same(loaded, expert)
    policy = MixturePolicy(PolicyConfig.tiny(expert_count=2, latent_dim=4))
    policy.load_expert(0, path)  # the path demo.pretrained_expert takes
    assert _same(policy.experts[0], expert) and policy.frozen.tolist() == [True, False]


def test_a_bit_flip_or_a_truncation_is_refused_in_one_line(tmp_path):
    path = tmp_path / "expert.pt"
    _expert().save(path)
    raw = bytearray(path.read_bytes())
    raw[len(raw) - 5] ^= 0x10  # a parameter's byte
    flipped = tmp_path / "flipped.pt"
    flipped.write_bytes(bytes(raw))
    cut = tmp_path / "cut.pt"
    cut.write_bytes(bytes(raw[: len(raw) // 2]))
    for bad in (flipped, cut):
        with pytest.raises(ValueError) as err:
            read_expert_file(bad)
        message = str(err.value)
        assert "\n" not in message and str(bad) in message and "SHA-256 does not match" in message
        assert "cannot be read as an expert checkpoint" in message


class _Marker:
    """Unpickling this object creates ``path`` (what a crafted file could do instead)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_torch_and_pickle_files_are_refused_without_being_unpickled(tmp_path):
    marker = tmp_path / "ran"
    crafted = tmp_path / "crafted.pt"
    buffer = io.BytesIO()
    torch.save({"kind": "eco.policy.expert", "config": {}, "state_dict": {"x": _Marker(marker)}}, buffer)
    crafted.write_bytes(buffer.getvalue())
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps(_Marker(marker)))
    for bad in (crafted, plain):
        with pytest.raises(ValueError, match="older torch expert file") as err:
            GraphTransformerExpert.load(bad)
        assert f"eco upgrade {bad} --trust" in str(err.value) and "\n" not in str(err.value)
        with pytest.raises(ValueError, match="older torch expert file"):
            MixturePolicy(PolicyConfig.tiny(expert_count=2, latent_dim=4)).load_expert(0, bad)
    assert not marker.exists()


def test_an_older_torch_expert_file_converts_exactly_once_trusted(tmp_path, capsys):
    expert = _expert(seed=11)
    old = tmp_path / "expert.pt"
    torch.save(expert.checkpoint(), old)  # what GraphTransformerExpert.save wrote before
    original = old.read_bytes()
    with pytest.raises(ValueError, match="older torch expert file"):
        GraphTransformerExpert.load(old)
    assert upgrade_main([str(old)]) == 2  # without --trust nothing is loaded
    assert old.read_bytes() == original and "--trust" in capsys.readouterr().err
    assert upgrade_main([str(old), "--trust"]) == 0
    assert "the old file is" in capsys.readouterr().out
    assert (tmp_path / "expert.pt.v1").read_bytes() == original
    converted = GraphTransformerExpert.load(old)
    assert converted.config == expert.config and _same(converted, expert)
    assert upgrade_main([str(old), "--trust"]) == 2  # nothing left to convert
    assert "already an expert file" in capsys.readouterr().err


def test_a_checkpoint_without_a_newer_setting_reads_it_as_its_default():
    """A checkpoint written before a setting existed (here ``encoder.unet_dtype``) loads into an
    expert with that setting at its default, and is refused, naming the setting, by one that
    asks for another value."""
    import dataclasses

    from eco.policy.expert import expert_state

    expert = _expert()
    old = expert.checkpoint()
    del old["config"]["encoder"]["unet_dtype"]
    same = GraphTransformerExpert(expert.config)
    assert set(expert_state(old, same, "expert 0")) == set(expert.state_dict())
    other = dataclasses.replace(expert.config, encoder=dataclasses.replace(expert.config.encoder, unet_dtype="bfloat16"))
    with pytest.raises(ValueError, match="unet_dtype"):
        expert_state(old, GraphTransformerExpert(other), "expert 0")
