"""``assys virtual-robot`` command line."""

import argparse

import numpy as np
import pytest

from assys.cli import main
from assys.sim.cli import _poses, _tool


def test_help_lists_fault_injection_and_program_options(capsys):
    with pytest.raises(SystemExit) as info:
        main(["virtual-robot", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for option in ("--port", "--rmi-port", "--program", "--fault-delay", "--fault-garbage", "--fault-drop-after"):
        assert option in text


def test_program_and_tool_parsing(tmp_path):
    np.testing.assert_allclose(_poses("[[1,2,3,4,5,6],[7,8,9,10,11,12]]"), [[1, 2, 3, 4, 5, 6], [7, 8, 9, 10, 11, 12]])
    path = tmp_path / "program.json"
    path.write_text("[[800, 0, 400, 180, 0, 0]]")
    assert _poses(str(path)).shape == (1, 6)
    with pytest.raises(argparse.ArgumentTypeError, match="shape"):
        _poses("[[1, 2, 3]]")
    with pytest.raises(argparse.ArgumentTypeError, match="JSON"):
        _poses("[oops")
    with pytest.raises(argparse.ArgumentTypeError, match="x,y,z,W,P,R"):
        _tool("1,2")


def test_unreachable_program_is_a_clear_error(capsys):
    assert main(["virtual-robot", "--port", "0", "--rmi-port", "0", "--program", "[[5000, 0, 400, 180, 0, 0]]"]) == 1
    assert "outside workspace" in capsys.readouterr().err
