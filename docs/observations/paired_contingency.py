"""docs/observations.md: when the belief-based policies first leave NoOp, with the synthetic and
with the learned observation model, flight for flight (the two arms fly the same scenarios).

python docs/observations/paired_contingency.py obs-syn obs-learned
"""

import statistics
import sys

from uascma.campaign.store import open_existing


def first_contingency(folder):
    with open_existing(folder) as store:
        return {(r["policy"], r["battery"], r["run"]): r for r in store.rows()}


a, b = (first_contingency(d) for d in sys.argv[1:3])
for policy in ("map-mdp", "pomdp"):
    diffs, after = [], []
    for key, ra in sorted(a.items()):
        rb = b[key]
        fa, fb = ra["extra"]["first_contingency"], rb["extra"]["first_contingency"]
        if key[0] != policy or fa is None or fb is None:
            continue
        diffs.append(fb[0] - fa[0])
        onset = ra["extra"]["scenario"]["spall_time_s"]
        if onset is not None and fa[0] >= onset:
            after.append((fa[0] - onset, fb[0] - onset))
    print(f"{policy}: {len(diffs)} paired flights; learned minus synthetic first contingency: "
          f"mean {statistics.mean(diffs):+.2f} s, min {min(diffs):+.0f} s, max {max(diffs):+.0f} s")
    if after:
        print(f"  {len(after)} diverted after a spall: mean delay after onset "
              f"{statistics.mean(x for x, _ in after):.2f} s (synthetic) vs "
              f"{statistics.mean(y for _, y in after):.2f} s (learned)")
