"""100 uploads of a 100-item mission through a UDP relay that drops 20 % of datagrams each way (fixed seed).

The vehicle is mavsdk 4's MissionRawServer. MAVSDK gives a transfer up after 5 tries of one item (a constant
in its C++), and at 20 % loss each way a round trip fails 36 % of the time, so a 100-item transfer meets five
failures in a row about every other time: the uploader then restarts the transfer (and the verification's
download restarts likewise). To keep the run to minutes, the vehicle's transfer timeout is 50 ms (MAVSDK's
default is 0.5 s) and ours 15 ms with 40 tries: on a real radio keep QGC's 1500 ms and 5.

Each upload is verified by reading the mission back; the script exits 1 unless all succeed and verify.

Run from the repository root (needs the test rigs in tests/conftest.py, i.e. the dev environment)::

    python benchmarks/lossy_link.py [--uploads 100] [--items 100] [--drop 0.2] [--seed 1] [--backend pymavlink]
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
    ap.add_argument("--uploads", type=int, default=100)
    ap.add_argument("--items", type=int, default=100)
    ap.add_argument("--drop", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--backend", choices=["pymavlink", "mavsdk"], default="pymavlink")
    ap.add_argument("--vehicle-timeout", type=float, default=0.05, help="MissionRawServer transfer timeout, s")
    ap.add_argument("--ack-timeout", type=float, default=0.015, help="our ack timeout, s")
    ap.add_argument("--retries", type=int, default=40)
    ap.add_argument("--restarts", type=int, default=20)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from conftest import LossyRelay, MissionServer, set_mavsdk_timeout, synthetic_mission
    from nica_mission.errors import LinkError
    from nica_mission.link import LinkOptions, open_session, upload

    mission = synthetic_mission(args.items - 3)
    server = MissionServer()
    set_mavsdk_timeout(server.mavsdk, args.vehicle_timeout)
    relay = LossyRelay(server.port, drop=args.drop, seed=args.seed)
    options = LinkOptions(heartbeat_timeout_s=20.0, ack_timeout_s=args.ack_timeout, retries=args.retries,
                          restarts=args.restarts)
    ok = verified = restarts = acks_lost = 0
    seconds, failures = [], []
    t_all = time.perf_counter()
    try:
        with open_session(relay.url, options, backend=args.backend) as session:
            for k in range(args.uploads):
                t0 = time.perf_counter()
                try:
                    report = upload(None, mission, options, session=session)
                except LinkError as exc:
                    failures.append(f"upload {k}: {exc}")
                    seconds.append(time.perf_counter() - t0)
                    continue
                seconds.append(time.perf_counter() - t0)
                ok += 1
                verified += bool(report.verified)
                restarts += sum(n.startswith("restarted") for n in report.notes)
                acks_lost += sum("final MISSION_ACK was lost" in n for n in report.notes)
                if not args.json:
                    print(f"upload {k:3d}: {seconds[-1]:6.2f} s  verified={report.verified}  "
                          f"{'; '.join(report.notes)[:100]}", flush=True)
    finally:
        relay.close()
        server.close()
    total = time.perf_counter() - t_all
    result = {"backend": args.backend, "uploads": args.uploads, "items": len(mission.items), "drop": args.drop,
              "seed": args.seed, "succeeded": ok, "verified": verified, "upload_restarts": restarts,
              "final_acks_lost": acks_lost, "total_s": round(total, 1),
              "median_upload_verify_s": round(statistics.median(seconds), 2) if seconds else None,
              "max_upload_verify_s": round(max(seconds), 2) if seconds else None,
              "datagrams_passed": relay.passed, "datagrams_dropped": relay.dropped, "failures": failures}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.backend}: {ok}/{args.uploads} uploads of {len(mission.items)} items succeeded, {verified} "
              f"verified, through {args.drop:.0%} loss each way (seed {args.seed}); {restarts} upload restarts, "
              f"{acks_lost} final ACKs lost; {total:.0f} s in all, median {result['median_upload_verify_s']} s "
              f"per upload+verify; relay passed {relay.passed}, dropped {relay.dropped}")
        for f in failures:
            print(f"  {f}")
    return 0 if ok == verified == args.uploads else 1


if __name__ == "__main__":
    sys.exit(main())
