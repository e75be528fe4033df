"""The installed ``crover`` console script, as a user (or an outside test) runs it."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import base_scenario, dump_toml

CROVER = shutil.which("crover") or str(Path(sys.executable).with_name("crover"))


def run(*args, cwd=None):
    return subprocess.run([CROVER, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def test_scenarios_command():
    proc = run("scenarios")
    assert proc.returncode == 0, proc.stderr
    assert "scenario1" in proc.stdout.split()


def test_bad_scenario_one_line_no_traceback(tmp_path):
    data = base_scenario()
    data["swarm"]["target"]["weights"] = [0.5]
    path = tmp_path / "bad.toml"
    path.write_text(dump_toml(data))
    proc = run("run", str(path), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith(f"error: {path}: swarm.target.weights: ")
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_usage_error_exit_2():
    proc = run("run", "--robots", "many")
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: ") and len(proc.stderr.strip().splitlines()) == 1


def test_an_unimplemented_part_says_so(tmp_path, monkeypatch, capsys):
    """Exit 1 with one line and no output folder (in-process: every method of the
    command line is implemented now, so a part that is not is simulated)."""
    import crover_opt.baselines as baselines
    from crover_opt.cli import main
    def not_yet(*args, **kwargs):
        raise NotImplementedError("fc: not implemented")

    monkeypatch.setattr(baselines, "run_method", not_yet)
    assert main(["run", "uav_lab", "--robots", "3", "--out", str(tmp_path / "o"),
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "not implemented" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_sweep_refuses_a_bad_grid(tmp_path):
    (tmp_path / "bad.toml").write_text('[grid]\nscenarios = ["uav_lab"]\nseeds = [-1]\n')
    proc = run("sweep", "bad.toml", "--out", "o", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: ") and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


# ------------------------------------------------- issue 14: checks before the work

def _umask_022():
    os.umask(0o022)


def test_typo_in_a_table_name_is_refused_with_a_suggestion(tmp_path):
    data = base_scenario()
    data["planer"] = data.pop("planner")
    path = tmp_path / "typo.toml"
    path.write_text(dump_toml(data))
    proc = run("run", str(path), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"error: {path}: planer: unknown table; did you mean "
                                   "'planner'?")
    assert not (tmp_path / "out").exists()


def test_unwritable_out_is_refused_before_the_run(tmp_path):
    start = time.monotonic()
    proc = run("run", "uav_lab", "--out", "/proc/x", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: /proc/x: --out: cannot be written")
    assert len(proc.stderr.strip().splitlines()) == 1
    assert time.monotonic() - start < 30          # refused, not simulated first
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_numbers_are_usage_errors(value):
    proc = run("run", "uav_lab", f"--max-time={value}")
    assert proc.returncode == 2 and "finite" in proc.stderr, proc.stderr


def test_a_swarm_larger_than_the_map_is_refused_fast(tmp_path):
    start = time.monotonic()
    proc = run("run", "ddr_lab", "--robots", "100000", cwd=tmp_path)
    assert proc.returncode == 2
    assert ": swarm.robots (--robots): 100000 robots of radius 0.1 m cover" in proc.stderr
    assert time.monotonic() - start < 30          # minutes in the placement loop before
    assert list(tmp_path.iterdir()) == []


def test_unreachable_scheduler_is_refused_within_10_s(tmp_path):
    import socket

    (tmp_path / "s.toml").write_text('[grid]\nscenarios = ["uav_lab"]\nrobots = [3]\n')
    # A port that nothing listens on: held bound (not listening) for the whole test, so a
    # connect is refused and no other process can take the port in between.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        start = time.monotonic()
        proc = run("sweep", "s.toml", "--scheduler", f"tcp://127.0.0.1:{port}", "--out", "o",
                   cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "--scheduler: no scheduler answers" in proc.stderr
    assert time.monotonic() - start < 10
    assert not (tmp_path / "o").exists()


def test_files_follow_the_umask_and_the_run_animates(tmp_path):
    proc = subprocess.run([CROVER, "run", "uav_lab", "--robots", "3", "--max-macro-steps",
                           "1", "--controller", "fast", "--quiet", "--out", str(tmp_path / "r")],
                          capture_output=True,
                          text=True, timeout=300, preexec_fn=_umask_022)
    assert proc.returncode == 3, proc.stderr
    files = sorted((tmp_path / "r").iterdir())
    assert [p.name for p in files] == ["metrics.json", "plan.json", "trajectories.npz",
                                       "trajectories.png"]
    assert {oct(stat.S_IMODE(p.stat().st_mode)) for p in files} == {"0o644"}
    anim = subprocess.run([CROVER, "animate", str(tmp_path / "r"), "--max-frames", "5"],
                          capture_output=True, text=True, timeout=300, preexec_fn=_umask_022)
    assert anim.returncode == 0, anim.stderr
    gif = tmp_path / "r" / "animation.gif"
    assert gif.read_bytes()[:6] == b"GIF89a"
    assert oct(stat.S_IMODE(gif.stat().st_mode)) == "0o644"
    assert run("animate", str(tmp_path)).returncode == 2      # not a run folder


def test_help_documents_every_flag():
    from crover_opt.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name, parser in sub.choices.items():
        for action in parser._actions:
            if action.dest == "help":
                continue
            assert action.help, (name, action.dest)
            takes_value = action.nargs != 0 and action.option_strings
            if takes_value:
                assert "default" in action.help, (name, action.option_strings)
    proc = run("sweep", "--help")
    assert proc.returncode == 0
    assert "[grid]" in proc.stdout and "scenarios = [" in proc.stdout and "[cluster]" in proc.stdout


@pytest.mark.slow
def test_first_run_says_it_compiles_and_does_not_charge_it_to_t_c(tmp_path):
    """With an empty numba cache the kernels compile (~20 s) during set-up, with a message;
    t_c of that run stays that of a warm run."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}

    def crover_run(out):
        return subprocess.run([CROVER, "run", "uav_lab", "--robots", "3", "--max-macro-steps",
                               "2", "--controller", "fast", "--progress", "--out",
                               str(tmp_path / out)],
                              capture_output=True, text=True, timeout=600, env=env)

    cold = crover_run("cold")
    assert "compiling the controller's kernels (first run only)..." in cold.stderr
    warm = crover_run("warm")
    assert "compiling the controller's kernels" not in warm.stderr
    import json

    t_c = [json.loads((tmp_path / o / "metrics.json").read_text())["t_c_s"]
           for o in ("cold", "warm")]
    assert t_c[0] < 3 * t_c[1] + 1.0, t_c          # not the ~18 s of compilation


def test_an_unwritable_default_out_is_refused_before_the_run(tmp_path):
    (tmp_path / "results").write_text("a file where the default folder would go")
    proc = run("run", "uav_lab", "--robots", "3", cwd=tmp_path)
    assert proc.returncode == 2
    assert ": --out (default): results is not a directory" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_a_closed_pipe_is_not_an_internal_error():
    """`crover scenarios | head -1`: the reader leaves early; no error line, SIGPIPE's status."""
    proc = subprocess.run(f"'{CROVER}' scenarios | head -c 1 >/dev/null; "
                          "echo ${PIPESTATUS[0]} >&2", shell=True, executable="/bin/bash",
                          capture_output=True, text=True, timeout=120)
    status = int(proc.stderr.strip().splitlines()[-1])
    assert "error" not in proc.stderr
    assert status in (0, 141)


def test_a_small_map_with_default_planner_settings_runs(tmp_path):
    """12 x 10 m, [planner] left out: it was given the paper's 10 m grid and ended in an
    internal TypeError; its grid now comes from the map."""
    data = base_scenario()
    del data["planner"]
    data["workspace"]["bounds"] = [0.0, 12.0, 0.0, 10.0]
    data["obstacles"] = [{"vertices": [[5, 3], [7, 3], [7, 7], [5, 7]]}]
    data["swarm"].update(robots=4, initial={"weights": [1.0], "means": [[2, 5]],
                                            "covariances": [[1, 0], [0, 1]]},
                         target={"weights": [1.0], "means": [[10, 5]],
                                 "covariances": [[1, 0], [0, 1]]})
    path = tmp_path / "small.toml"
    path.write_text(dump_toml(data))
    proc = run("run", str(path), "--max-macro-steps", "1", "--quiet", "--out",
               str(tmp_path / "out"))
    assert proc.returncode == 3, proc.stderr          # ran, and stopped early as asked
    assert (tmp_path / "out" / "metrics.json").is_file()
