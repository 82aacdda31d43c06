"""`smnet targets --amplitude`: a size the shapes can be made of, refused before any work."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize("amplitude", ["inf", "1e300", "0", "101"])
def test_an_absurd_amplitude_is_a_usage_error(cli, tmp_path, amplitude):
    out = tmp_path / "t.h5"
    code, _, err = cli("targets", "thermal", "-n", "2", "-o", out, "--amplitude", amplitude)
    assert code == 2 and "--amplitude" in err and "at most 100" in err, err
    assert "internal error" not in err and not out.exists()
