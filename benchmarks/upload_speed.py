"""Upload time of a 700-item mission on loopback to mavsdk 4's MissionRawServer, median of 5, both backends.

Measured per run: the upload transfer alone (MISSION_COUNT to the final MISSION_ACK), the read-back
verification, and the whole ``upload()`` call with a fresh connection (which includes waiting for the
vehicle's first HEARTBEAT, sent at 1 Hz, so up to a second of it is waiting, not transfer).

Run from the repository root (needs the test rigs in tests/conftest.py, i.e. the dev environment)::

    python benchmarks/upload_speed.py [--items 700] [--runs 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, "tests"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=700)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from conftest import MissionServer, synthetic_mission
    from nica_mission.link import LinkOptions, items_for_autopilot, open_session, upload

    mission = synthetic_mission(args.items - 3)  # home + takeoff + waypoints + land
    n = len(items_for_autopilot(mission, "ardupilot"))
    options = LinkOptions(heartbeat_timeout_s=10.0)
    results = {}
    for backend in ("pymavlink", "mavsdk"):
        server = MissionServer()
        try:
            transfer, verify, whole = [], [], []
            with open_session(server.url, options, backend=backend) as session:
                for _ in range(args.runs):
                    t0 = time.perf_counter()
                    report = upload(None, mission, options, session=session)
                    total = time.perf_counter() - t0
                    assert report.verified, report.differences
                    transfer.append(report.upload.seconds)
                    verify.append(total - report.upload.seconds)
            for _ in range(args.runs):
                t0 = time.perf_counter()
                report = upload(server.url, mission, options, backend=backend)
                whole.append(time.perf_counter() - t0)
                assert report.verified
        finally:
            server.close()
        results[backend] = {"items": n, "runs": args.runs,
                            "upload_median_s": round(statistics.median(transfer), 4),
                            "verify_median_s": round(statistics.median(verify), 4),
                            "connect_upload_verify_median_s": round(statistics.median(whole), 3)}
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for backend, r in results.items():
            print(f"{backend:9s} {r['items']} items: upload {r['upload_median_s'] * 1000:.0f} ms, read-back "
                  f"verify {r['verify_median_s'] * 1000:.0f} ms, connect+upload+verify "
                  f"{r['connect_upload_verify_median_s']:.2f} s (medians of {r['runs']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
