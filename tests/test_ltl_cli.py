"""The command line around full LTL: `dqverify automaton`, HOA files in specs (hostile ones
exit 2 naming the file and key), export of automaton controllers."""

import json
from pathlib import Path

import pytest

from dqverify.cli import main
from dqverify.io.hoa import read_hoa

SPECS = Path(__file__).resolve().parent.parent / "specs"


def test_automaton_command_writes_hoa(tmp_path, capsys):
    out = tmp_path / "f.hoa"
    assert main(["automaton", "F (a & F b) & G !o", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "states" in text and "priorities" in text
    dpa = read_hoa(out.read_text())
    assert set(dpa.atoms) == {"a", "b", "o"}
    assert main(["automaton", "G F a", "--hoa"]) == 0
    assert capsys.readouterr().out.startswith("HOA: v1")


@pytest.mark.parametrize("argv", [["automaton", "F (a &"], ["automaton", "F a", "--atoms", "b"],
                                  ["automaton", " & ".join(f"F a{k}" for k in range(13))]])
def test_automaton_command_bad_input(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("dqverify: error:") and "Traceback" not in err


def _spec_with(tmp_path, hoa_text):
    spec = (SPECS / "integrator_ordering.toml").read_text()
    spec = spec.replace('formula = "!b U a & F b & G !block"',
                        'formula = "!b U a & F b & G !block"\nformula_automaton = "x.hoa"')
    (tmp_path / "x.hoa").write_bytes(hoa_text if isinstance(hoa_text, bytes)
                                     else hoa_text.encode())
    p = tmp_path / "s.toml"
    p.write_text(spec)
    return p


HOSTILE = [
    b"",
    b"HOA: v1\nStates: 1\nStart: 0\nAP: 1 \"a\"\nAcceptance: 1 Inf(0)\n--BODY--\nState: 0\n[0] 7\n--END--\n",
    b"HOA: v1\nStart: 0\nAP: 1 \"zz\"\nAcceptance: 1 Inf(0)\n--BODY--\nState: 0\n[t] 0 {0}\n--END--\n",
    b"HOA: v1\nStart: 0\nAP: 1 \"a\"\nAcceptance: 1 Inf(0)\n--BODY--\nState: 0\n[t] 0 {0}\n[0] 0\n--END--\n",
    b"\xff\xfe\x00junk",
    b"HOA: v1\nStates: 99999999999\n",
]


@pytest.mark.parametrize("text", HOSTILE)
def test_hostile_hoa_in_a_spec_exit_2(tmp_path, capsys, text):
    spec = _spec_with(tmp_path, text)
    assert main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "formula_automaton" in err and "Traceback" not in err


def test_hoa_from_our_writer_in_a_spec(tmp_path, capsys):
    assert main(["automaton", "!b U a & F b & G !block", "--hoa"]) == 0
    hoa = capsys.readouterr().out
    spec = _spec_with(tmp_path, hoa)
    assert main(["verify", str(spec), "--out", str(tmp_path / "o"), "-q", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["automaton"]["source"].endswith("x.hoa")
    assert rep["model_check"]["holds"] and rep["controller_check"]["holds"]


def test_export_of_automaton_controllers(tmp_path, capsys):
    spec = str(SPECS / "integrator_ordering.toml")
    g = tmp_path / "cl.graphml"
    assert main(["export", spec, "--graph", str(g), "-q"]) == 0
    assert g.exists() and "automaton_state" in g.read_text()
    assert main(["export", spec, "--controller-c", str(tmp_path / "c"), "-q"]) == 0
    assert "delta" in (tmp_path / "c" / "dqv.c").read_text()  # the automaton's table in C
