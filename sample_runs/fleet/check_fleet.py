"""Check a fleet diagnosis of a simulated fleet against what was injected.

    python check_fleet.py runs/fleet/truth.csv runs/out/fleet.h5

Prints the score (faults found with the right kind; the intervals that miss the truth and the
false alarms of the healthy records, each against its binomial bound at 1 %) and exits 1 when
any check fails.
"""

from __future__ import annotations

import sys

from sysdiag.artifacts.fleet_io import read_fleet_table
from sysdiag.fleet.design import score_fleet
from sysdiag.pipeline.fleet import read_truth


def main(truth_path: str, table_path: str) -> int:
    rows, _ = read_fleet_table(table_path)
    score = score_fleet(rows, read_truth(truth_path))
    print(
        f"injected faults: {score['faulty_records']}, found {score['found']}, "
        f"right kind {score['right_kind']}, interval holds the truth in "
        f"{score['covered']} ({100 * score['coverage']:.1f} %): {score['interval_misses']} "
        f"miss(es), chance exceeds {score['interval_miss_bound']} for 95 % intervals in 1 % "
        "of fleets"
    )
    print(
        f"healthy records: {score['healthy_records']}, false alarms {score['false_alarms']} "
        f"(binomial bound at 1 %: {score['false_alarm_bound']}), errors {score['errors']}"
    )
    for what in ("missed", "wrong"):
        for item in score[what]:
            print(f"{what}: {item}")
    print("fleet check: " + ("passed" if score["ok"] else "FAILED"))
    return 0 if score["ok"] else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
