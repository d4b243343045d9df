#!/usr/bin/env python3
"""Joint PD + gravity compensation in Python, driving a torqueloop plant.

    torqueloop run configs/planar2r_pd_gravity.toml --external-controller &
    python3 python/examples/pd_gravity.py --config configs/planar2r_pd_gravity.toml

    torqueloop run configs/panda_pd_gravity.toml --external-controller &
    python3 python/examples/pd_gravity.py --config configs/panda_pd_gravity.toml

tau = Kp (q_d - q) - Kd qd + g(q), with the gains of the experiment's
[controller] (law "pd_gravity", kp/kd a number or one per joint) and the
goal of its [trajectory.joint] type = "hold". g(q) is Pinocchio's
computeGeneralizedGravity on the experiment's own URDF, with the robot file's
gravity vector. Options: --spin (busy-wait for states), --core/--priority
(pin + SCHED_FIFO), --timing FILE (per-tick compute and answer times as JSON).
"""

import argparse
import json
import sys
import time

import numpy as np
import pinocchio as pin

from torqueloop_client import Client, PlantLost, Refused, experiment_of


def per_joint(v, n, what):
    a = np.asarray(v if isinstance(v, list) else [v] * n, dtype=float)
    if a.shape != (n,):
        raise SystemExit(f"{what}: {len(a)} values for {n} joints")
    return a


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True, help="the experiment file the plant runs")
    ap.add_argument("--spin", action="store_true", help="busy-wait for states")
    ap.add_argument("--core", type=int, help="pin to this CPU core")
    ap.add_argument("--priority", type=int, help="SCHED_FIFO priority")
    ap.add_argument("--attach-timeout", type=float, default=10.0)
    ap.add_argument("--timing", help="write per-tick compute statistics to this JSON file")
    args = ap.parse_args()

    exp = experiment_of(args.config)
    model = pin.buildModelFromUrdf(exp["urdf"])
    model.gravity.linear = np.asarray(exp["gravity"], dtype=float)
    data = model.createData()
    n = model.nv

    ctrl = exp["controller"]
    if ctrl.get("law") != "pd_gravity":
        raise SystemExit(f"{args.config}: [controller] law must be \"pd_gravity\"")
    kp = per_joint(ctrl["kp"], n, "kp")
    kd = per_joint(ctrl.get("kd", list(2.0 * np.sqrt(kp))), n, "kd")
    joint = exp["trajectory"].get("joint", {})
    if joint.get("type") != "hold":
        raise SystemExit(f"{args.config}: needs [trajectory.joint] type = \"hold\"")
    q_d = np.asarray(joint.get("q", exp["q0"]), dtype=float)
    qd_d = np.zeros(n)

    compute_ns = []
    try:
        with Client(
            exp["name"],
            dof=n,
            wait="spin" if args.spin else "event",
            core=args.core,
            priority=args.priority,
            attach_timeout=args.attach_timeout,
        ) as client:
            for w in client.realtime_warnings:
                print(f"pd_gravity.py: warning: {w}", file=sys.stderr)
            for state in client.states():
                t0 = time.perf_counter_ns()
                q, qd = state.q, state.qd
                g = pin.computeGeneralizedGravity(model, data, q)
                tau = kp * (q_d - q) + kd * (qd_d - qd) + g
                t1 = time.perf_counter_ns()
                # The reference is constant: given with the first answer only.
                if client.ticks == 0:
                    client.answer(tau, q_d, qd_d)
                else:
                    client.answer(tau)
                compute_ns.append((t1 - t0, time.perf_counter_ns() - t1))
            print(
                f"pd_gravity.py: {client.ticks} commands"
                + (", interrupted" if client.interrupted else "")
            )
    except Refused as e:
        print(f"pd_gravity.py: {e}", file=sys.stderr)
        return 2
    except PlantLost as e:
        print(f"pd_gravity.py: {e}", file=sys.stderr)
        return 4
    if compute_ns:
        c = np.asarray(compute_ns) / 1e3
        stats = {"ticks": len(c)}
        for k, what in enumerate(("compute", "answer")):
            stats[f"{what}_us_p50"] = float(np.percentile(c[:, k], 50))
            stats[f"{what}_us_p99"] = float(np.percentile(c[:, k], 99))
        print(
            "pd_gravity.py: compute (Pinocchio gravity + law) p50 "
            f"{stats['compute_us_p50']:.1f} µs, p99 {stats['compute_us_p99']:.1f} µs; "
            f"answer p50 {stats['answer_us_p50']:.1f} µs"
        )
        if args.timing:
            with open(args.timing, "w") as f:
                json.dump(stats, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
