"""Seconds per source line of ``FastDMPC._solve`` on one captured control step (a line
tracer; the time of a line includes the calls it makes)::

    python scripts/perf/line_times.py DIR/step_<s>.pkl [N_LINES]
"""

import collections
import sys
import time

import crover_opt.micro.fast_dmpc as fd

path, top = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 25
sys.argv = [sys.argv[0], path, "0"]
code = fd.FastDMPC._solve.__code__
spent = collections.Counter()
state = {"line": None, "t": 0.0, "on": False}


def tracer(frame, event, arg):
    if frame.f_code is not code:
        return None

    def local(frame, event, arg):
        now = time.perf_counter()
        if state["on"] and state["line"] is not None:
            spent[state["line"]] += now - state["t"]
        state["line"] = frame.f_lineno if event == "line" else None
        state["t"] = time.perf_counter()
        return local
    return local


original = fd.FastDMPC._solve
calls = {"n": 0}


def traced(self, *a):
    calls["n"] += 1
    state["on"] = calls["n"] == 2      # the second (warm) step only
    sys.settrace(tracer if state["on"] else None)
    try:
        return original(self, *a)
    finally:
        sys.settrace(None)


fd.FastDMPC._solve = traced
exec(compile(open("scripts/perf/profile_crowd.py").read(), "profile_crowd.py", "exec"),
     {"__name__": "replay"})
lines = open(code.co_filename).read().splitlines()
total = sum(spent.values())
print(f"_solve {total * 1e3:.1f} ms")
for line, s in spent.most_common(top):
    print(f"{s * 1e3:8.1f} ms {100 * s / total:5.1f} %  {line}: {lines[line - 1].strip()[:80]}")
