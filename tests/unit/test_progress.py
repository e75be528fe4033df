"""The run's progress bar keeps moving while no robot arrives (it froze for minutes on a
10,000-robot run: tqdm's count-based redraws wait for the count to change)."""

from __future__ import annotations

from crover_opt.sim import loop
from crover_opt.sim.loop import Tally, _Progress


def test_bar_redraws_on_a_clock_while_the_count_stands_still(capsys, monkeypatch):
    clock = iter(float(t) for t in range(1000))
    monkeypatch.setattr(loop.time, "monotonic", lambda: next(clock))
    bar = _Progress(True, 10, "test")
    tally = Tally()
    for k in range(40):          # one second per call; 4 robots arrive at once at k = 10
        tally.macro_steps = k
        bar.show(0 if k < 10 else 4, tally, 0.1 * k)
    bar.close()
    drawn = capsys.readouterr().err
    assert all(f"macro step {k}," in drawn for k in range(40))   # every second redrawn


def test_bar_is_not_redrawn_faster_than_its_interval(capsys, monkeypatch):
    monkeypatch.setattr(loop.time, "monotonic", lambda: 5.0)   # the clock stands still
    bar = _Progress(True, 10, "test")
    tally = Tally()
    for k in range(1, 20):
        tally.macro_steps = k
        bar.show(0, tally, 0.1 * k)
    drawn = capsys.readouterr().err
    assert "macro step 1," in drawn and "macro step 19," not in drawn
    bar.show(3, tally, 2.0)                                  # a robot arrived: redrawn
    assert "macro step 19," in capsys.readouterr().err
    bar.close()


def test_quiet_wins_over_progress():
    """`--quiet` hides the bar even with `--progress` (and `--progress` shows it off a
    terminal)."""
    from argparse import Namespace

    from crover_opt.cli import _show_progress

    assert not _show_progress(Namespace(quiet=True, progress=True))
    assert _show_progress(Namespace(quiet=False, progress=True))
