"""The design-of-experiments round trip: `simulate --write-abaqus-inp/--write-abaqus` ->
`ingest --abaqus` -> `reproduce --mech`, with and without the `sim` extra."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from smnet_cli.io.datasets.raw import RawDataset

pytest.importorskip("skfem")


@pytest.fixture
def doe(cli, tmp_path, monkeypatch):
    """A planned run of 3 thermal trials: decks and reports side by side in doe/."""
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(
        "simulate", "thermal", "-n", "3", "--seed", "1",
        "--write-abaqus-inp", "doe", "--write-abaqus", "doe", "-o", "planned.h5",
    )  # fmt: skip
    assert code == 0, err
    return tmp_path


def test_the_round_trip_keeps_the_device(cli, doe):
    files = sorted(str(p.relative_to(doe)) for p in (doe / "doe").glob("*.rpt"))
    code, _, err = cli("ingest", "--abaqus", *files, "-o", "raw.h5")
    assert code == 0, err
    # each piece names the file it came from, truthfully
    assert "device thermal, as doe/trial_00001.inp says" in err
    assert "commands from doe/inputs.csv (found beside the reports" in err
    assert "metres assumed" not in err  # smnet's reports state their unit
    with RawDataset(doe / "raw.h5") as ds:
        assert ds.meta.device == "thermal"
        disp = ds.displacement(slice(None))
    code, _, err = cli("reproduce", "doe/inputs.csv", "--mech", "thermal", "-o", "shapes.npy")
    assert code == 0, err
    with RawDataset(doe / "planned.h5") as ds:
        rest = ds.rest
    shapes = np.load(doe / "shapes.npy")  # (3, n, 3)
    assert np.allclose(shapes - rest, disp, atol=1e-5)


def test_a_table_in_the_working_folder_is_said_to_be_there(cli, doe):
    (doe / "doe" / "inputs.csv").rename(doe / "inputs.csv")
    for deck in (doe / "doe").glob("trial_*.inp"):
        deck.unlink()
    files = sorted(str(p.relative_to(doe)) for p in (doe / "doe").glob("*.rpt"))
    code, _, err = cli("ingest", "--abaqus", *files, "-o", "raw.h5")
    assert code == 0, err
    assert "commands from inputs.csv (found in the working folder" in err
    assert "beside the reports" not in err
    # no decks: the reports' own header names the device
    assert "device thermal, as doe/trial_00001.rpt says" in err
    with RawDataset(doe / "raw.h5") as ds:
        assert ds.meta.device == "thermal"


def test_a_given_table_still_takes_the_device_from_the_decks(cli, doe):
    files = sorted(str(p.relative_to(doe)) for p in (doe / "doe").glob("*.rpt"))
    code, _, err = cli("ingest", "--abaqus", *files, "--controls", "doe/inputs.csv", "-o", "r.h5")
    assert code == 0, err
    with RawDataset(doe / "r.h5") as ds:
        assert ds.meta.device == "thermal"


_BLOCK_SKFEM = (
    "import sys\n"
    "class _Blocker:\n"
    "    def find_spec(self, name, path=None, target=None):\n"
    "        if name == 'skfem' or name.startswith('skfem.'):\n"
    "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
    "sys.meta_path.insert(0, _Blocker())\n"
    "from smnet_cli.cli import main\n"
    "sys.argv = ['smnet', *sys.argv[1:]]\n"
    "main()\n"
)


def test_decks_without_the_sim_extra_exit_3_before_any_output(tmp_path):
    args = ["simulate", "thermal", "-n", "4", "--seed", "1", "--write-abaqus-inp", "doe"]
    args += ["--write-abaqus", "doe", "-o", "planned.h5"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(
        [sys.executable, "-c", _BLOCK_SKFEM, *args],
        capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 3, r.stderr
    assert "pip install 'smnet-cli[sim]'" in r.stderr and "internal error" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 2  # the error and its hint
    assert not (tmp_path / "doe").exists() and not (tmp_path / "planned.h5").exists()
    assert os.listdir(tmp_path) == []
