"""Compare two output pickles of replay_crowd.py array by array (bit for bit)::

    python scripts/perf/compare_outputs.py A.pkl B.pkl
"""

import pickle
import sys

import numpy as np

with open(sys.argv[1], "rb") as f:
    a = pickle.load(f)
with open(sys.argv[2], "rb") as f:
    b = pickle.load(f)
bad = 0
for case in sorted(set(a) | set(b)):
    if case not in a or case not in b:
        print(case, "missing in one")
        bad += 1
        continue
    for key in sorted(set(a[case]) | set(b[case])):
        x, y = a[case].get(key), b[case].get(key)
        same = (np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
                and np.asarray(x).dtype == np.asarray(y).dtype) if x is not None \
            else y is None
        if not same:
            print(case, key, "DIFFERS")
            bad += 1
print("identical" if bad == 0 else f"{bad} differences", f"({len(a)} cases)")
sys.exit(1 if bad else 0)
