"""What a terminal shows while `show` and `plan --plot` work (seconds each), and that a pipe gets none of it."""

from __future__ import annotations

import io
import sys

from conftest import DEFAULT_DTM, DEFAULT_SPEC
from nica_mission.cli import main


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_show_says_what_it_does_on_a_terminal_only(default_mission, tmp_path, monkeypatch, capsys):
    from nica_mission.formats import write_mission

    plan = tmp_path / "m.plan"
    write_mission(plan, default_mission)
    tty = _Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["show", str(plan), "--dtm", DEFAULT_DTM, "-o", str(tmp_path / "a.png")]) == 0
    lines = tty.getvalue().splitlines()
    assert lines[0] == f"reading and validating {plan} ..." and lines[1] == f"drawing {tmp_path / 'a.png'} ..."
    monkeypatch.undo()
    capsys.readouterr()
    assert main(["show", str(plan), "--dtm", DEFAULT_DTM, "-o", str(tmp_path / "b.png")]) == 0
    assert capsys.readouterr().err == ""


def test_plan_plot_draws_a_bar_then_says_it_draws(tmp_path, monkeypatch):
    tty = _Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    png = tmp_path / "p.png"
    assert main(["plan", DEFAULT_SPEC, "-o", str(tmp_path / "p.plan"), "--plot", str(png), "--iterations", "30",
                 "--json"]) == 0
    text = tty.getvalue()
    assert "[" in text and "/30 best " in text             # the optimizer's bar, iteration by iteration
    assert text.rstrip().endswith(f"drawing {png} ...")
