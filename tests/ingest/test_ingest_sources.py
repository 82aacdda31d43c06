"""`smnet ingest --abaqus out/*.rpt` with no --controls: where the commands come from."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from smnet_cli.io.datasets.raw import RawDataset


@pytest.fixture
def out(tmp_path, fixtures, monkeypatch):
    """Three reports in out/, no commands table yet; the working folder is tmp_path."""
    (tmp_path / "out").mkdir()
    for k in (1, 2, 3):
        shutil.copy(fixtures / "ingest" / f"trial_{k:03d}.rpt", tmp_path / "out")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _files(d):
    return sorted(f"out/{p.name}" for p in (d / "out").glob("*.rpt"))


@pytest.mark.parametrize("name", ["inputs.csv", "controls.csv", "commands.csv", "input_demo.csv"])
def test_a_table_beside_the_reports(cli, out, fixtures, name):
    shutil.copy(fixtures / "ingest" / "inputs_order.csv", out / "out" / name)
    code, _, err = cli("ingest", "--abaqus", *_files(out))
    assert code == 0, err
    assert f"commands from out/{name}" in err and "wrote raw.h5" in err
    with RawDataset(out / "raw.h5") as ds:
        want = np.loadtxt(fixtures / "ingest" / "inputs_order.csv", delimiter=",")
        assert np.array_equal(ds.commands, want)


def test_the_working_folder_is_looked_at_too(cli, out, fixtures):
    shutil.copy(fixtures / "ingest" / "inputs_order.csv", out / "inputs.csv")
    code, _, err = cli("ingest", "--abaqus", *_files(out))
    assert code == 0 and "commands from inputs.csv (found in the working folder" in err, err


def test_several_paper_tables_ask_which(cli, out, fixtures):
    for name in ("input_a.csv", "input_b.csv"):
        shutil.copy(fixtures / "ingest" / "inputs_order.csv", out / "out" / name)
    code, _, err = cli("ingest", "--abaqus", *_files(out))
    assert code == 2 and "input_a.csv" in err and "--controls" in err
    assert not (out / "raw.h5").exists()


def test_no_commands_anywhere_lists_the_three_ways(cli, out):
    code, _, err = cli("ingest", "--abaqus", *_files(out), "-o", "raw.h5")
    assert code == 2 and "--controls" in err and "inputs.csv" in err and ".inp" in err
    assert len(err.strip().splitlines()) == 2  # the error and its hint
    assert not (out / "raw.h5").exists()


def test_decks_with_a_broken_parameter_line(cli, out):
    for k in (1, 2, 3):
        deck = "*Heading\n x\n*Parameter\nA = 0.1\nB = 0.2\n*Include, input=mesh.inp\n"
        if k == 2:
            deck = deck.replace("B = 0.2", "B = zero")
        (out / "out" / f"trial_{k:03d}.inp").write_text(deck)
    code, _, err = cli("ingest", "--abaqus", *_files(out))
    assert code == 1 and "trial_002.inp:5" in err and "*Parameter" in err, err


def test_decks_without_a_device_give_the_commands_in_their_order(cli, out):
    for k in (1, 2, 3):
        (out / "out" / f"trial_{k:03d}.inp").write_text(
            f"*Heading\n*Parameter\nLEFT = {k / 10}\nRIGHT = {-k / 10}\n*Step\n*End Step\n"
        )
    code, _, err = cli("ingest", "--abaqus", *_files(out))
    assert code == 0, err
    with RawDataset(out / "raw.h5") as ds:
        assert np.allclose(ds.commands, [[0.1, -0.1], [0.2, -0.2], [0.3, -0.3]])


def test_decks_naming_a_device_that_is_not_built_in_store_custom(cli, out):
    """Decks of a lab's device file name it; without --mech FILE it cannot be loaded by name."""
    for k in (1, 2, 3):
        (out / "out" / f"trial_{k:03d}.inp").write_text(
            "** smnet: device=mylab seed=0 trial=t index=1 of=3\n"
            f"*Heading\n*Parameter\nLEFT = {k / 10}\nRIGHT = {-k / 10}\n*Step\n*End Step\n"
        )
    code, _, err = cli("ingest", "--abaqus", *_files(out))
    assert code == 0, err
    assert "device 'mylab', which is not built in" in err and "--mech FILE" in err
    with RawDataset(out / "raw.h5") as ds:
        assert ds.meta.device == "custom"


def test_a_labs_own_decks_beside_a_table_are_not_read_for_commands(cli, out, fixtures):
    """Abaqus decks of the lab's own (no smnet header, no *Parameter block) beside the reports:
    the table gives the commands and the decks are only looked at for a device line."""
    shutil.copy(fixtures / "ingest" / "inputs_order.csv", out / "out" / "inputs.csv")
    for k in (1, 2, 3):
        (out / "out" / f"trial_{k:03d}.inp").write_text("*Heading\n*Node\n1, 0., 0., 0.\n")
    code, _, err = cli("ingest", "--abaqus", *_files(out), "-o", "raw.h5")
    assert code == 0, err
    assert "commands from out/inputs.csv (found beside the reports" in err
