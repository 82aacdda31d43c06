"""Checkpoints: atomic save, weights_only load, clear errors for anything else."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from smnet_cli.errors import InputError  # noqa: E402
from smnet_cli.training.checkpoint import load_checkpoint, save_checkpoint  # noqa: E402


def _payload(name="x"):
    m = torch.nn.Linear(3, 2)
    return {
        "model_name": name,
        "config": {"w": [1, 2]},
        "state_dict": m.state_dict(),
        "n_actuators": 2,
        "device_spec": {"name": "d"},
        "scores": {"r2": 0.5},
        "rng": {"torch": torch.get_rng_state()},
        "history": [{"epoch": 1, "x": 0.25}],
    }


def test_roundtrip_with_weights_only(tmp_path):
    payload = _payload()
    p = save_checkpoint(tmp_path / "a.pt", payload)
    assert [x.name for x in tmp_path.iterdir()] == ["a.pt"]  # no temporary file left
    ck = load_checkpoint(p)
    assert ck["format"] == "smnet-checkpoint" and ck["config"] == {"w": [1, 2]}
    assert torch.equal(ck["state_dict"]["weight"], payload["state_dict"]["weight"])
    assert torch.equal(ck["rng"]["torch"], payload["rng"]["torch"])
    assert ck["history"] == [{"epoch": 1, "x": 0.25}]
    assert set(ck["versions"]) == {"smnet_cli", "torch", "numpy"}
    save_checkpoint(p, _payload())  # replacing is allowed (last.pt every epoch)


def test_run_folder_resolves_to_best(tmp_path):
    save_checkpoint(tmp_path / "last.pt", _payload("last"))
    save_checkpoint(tmp_path / "best.pt", _payload("best"))
    assert load_checkpoint(tmp_path)["model_name"] == "best"
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no best.pt or last.pt"):
        load_checkpoint(tmp_path / "empty")


def test_refuses_code_and_foreign_files(tmp_path):
    torch.save({"format": "smnet-checkpoint", "obj": InputError("x")}, tmp_path / "evil.pt")
    with pytest.raises(InputError, match="refusing to load"):
        load_checkpoint(tmp_path / "evil.pt")
    torch.save({"state_dict": {}}, tmp_path / "plain.pt")
    with pytest.raises(InputError, match="not an smnet checkpoint"):
        load_checkpoint(tmp_path / "plain.pt")
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(InputError, match="not a PyTorch checkpoint"):
        load_checkpoint(tmp_path / "text.pt")
    torch.save({"format": "smnet-checkpoint", "format_version": 99}, tmp_path / "new.pt")
    with pytest.raises(InputError, match="newer"):
        load_checkpoint(tmp_path / "new.pt")
    torch.save({"format": "smnet-checkpoint", "format_version": 1}, tmp_path / "bare.pt")
    with pytest.raises(InputError, match="lacks fields"):
        load_checkpoint(tmp_path / "bare.pt")


def test_retired_config_keys_at_their_neutral_values_are_dropped_on_load(tmp_path):
    # an anchored model saved when it had the (off) height-map options; one that used it fails
    from smnet_cli.errors import SmnetError

    old = {"k": 48, "grid": 0, "grid_cut": 0.3, "grid_extent": 1.2, "grid_gain": 4.0}
    save_checkpoint(tmp_path / "a.pt", {**_payload("anchored"), "config": old})
    assert load_checkpoint(tmp_path / "a.pt")["config"] == {"k": 48}
    save_checkpoint(tmp_path / "b.pt", {**_payload("anchored"), "config": {**old, "grid": 5}})
    with pytest.raises(SmnetError, match="grid=5"):
        load_checkpoint(tmp_path / "b.pt")
