#!/usr/bin/env python3
"""Copy the reference values the tests use into tests/data/reference/<robot>.json.

The shared reference data (../shared/reference/cases/<robot>.json, computed
with Pinocchio 4.1.0; see its README.md) holds ten public states per robot
with every derived quantity, plus a free-fall simulation. The tests must not
read the shared tree, so this script copies what they need into the
project, trimmed to the fields the tests check:

* header: robot, dof, gravity, ee_frame, frames (the names in each state's
  frame_placements), lambda_linear_rows, cond_max;
* per state: id, q, qd, qdd, tau, rnea_tau, gravity_g, coriolis_Cqd,
  mass_matrix, aba_qdd, ee_placement, frame_placements, joint_placements,
  jacobian_lwa, jdot_qd_lwa, lambda_linear {rows, valid, cond, matrix},
  lambda_full ({valid, cond, matrix} or null when dof < 6);
* simulation: q0, qd0, tau, record_times and the RK4 h = 1e-3 run
  (h, steps, q, qd, energy0, energy).

Numbers are written with Python's repr, the shortest text that parses back
to the same double, so no precision is lost. Each output records the source
file (relative to the repository root) and its sha256.

Usage: python3 tools/import_reference.py [robot ...]   (default: all four)
       [--ref-dir DIR] [--out-dir DIR] [--check]
--check regenerates in memory and exits 1 if an output file differs (or is
missing), without writing anything. Standard library only.
"""

import argparse
import hashlib
import json
import math
import os
import sys

ROBOTS = ["planar2r", "panda", "ur5", "puma560"]
HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
DEFAULT_REF = os.path.join(os.path.dirname(REPO), "shared", "reference")
DEFAULT_OUT = os.path.join(REPO, "tests", "data", "reference")

STATE_FIELDS = [
    "id",
    "q",
    "qd",
    "qdd",
    "tau",
    "rnea_tau",
    "gravity_g",
    "coriolis_Cqd",
    "mass_matrix",
    "aba_qdd",
    "ee_placement",
    "frame_placements",
    "joint_placements",
    "jacobian_lwa",
    "jdot_qd_lwa",
    "lambda_linear",
    "lambda_full",
]


class ImportError_(Exception):
    """A reference file does not have the shape this script expects."""


def fail(where, msg):
    raise ImportError_(f"{where}: {msg}")


def check_finite(where, x):
    """Every number in x must be finite (serde_json cannot read NaN/inf)."""
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return
    if isinstance(x, (int, float)):
        if not math.isfinite(x):
            fail(where, f"non-finite number {x!r}")
    elif isinstance(x, list):
        for i, y in enumerate(x):
            check_finite(f"{where}[{i}]", y)
    elif isinstance(x, dict):
        for k, y in x.items():
            check_finite(f"{where}.{k}", y)


def check_shape(where, x, shape):
    """x must be a (nested) list of numbers with the given shape."""
    if not shape:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            fail(where, f"expected a number, got {type(x).__name__}")
        return
    if not isinstance(x, list) or len(x) != shape[0]:
        got = len(x) if isinstance(x, list) else type(x).__name__
        fail(where, f"expected {shape[0]} entries, got {got}")
    for i, y in enumerate(x):
        check_shape(f"{where}[{i}]", y, shape[1:])


def get(where, d, key):
    if not isinstance(d, dict) or key not in d:
        fail(where, f"missing field {key!r}")
    return d[key]


def lambda_block(where, blk, k, with_rows):
    """Trim a lambda_linear / lambda_full entry; the matrix only when valid."""
    out = {}
    if with_rows:
        out["rows"] = get(where, blk, "rows")
    out["valid"] = bool(get(where, blk, "valid"))
    out["cond"] = get(where, blk, "cond")
    matrix = blk.get("matrix")
    if out["valid"]:
        check_shape(f"{where}.matrix", matrix, [k, k])
    out["matrix"] = matrix if out["valid"] else None
    return out


def trim(case, src_rel, digest):
    """The test fixture for one robot from its reference case file."""
    robot = get("case", case, "robot")
    n = get(robot, case, "nv")
    if get(robot, case, "nq") != n:
        fail(robot, "nq != nv (the project has 1-DOF joints only)")
    if get(robot, case, "schema_version") != 1:
        fail(robot, f"unknown schema_version {case['schema_version']!r}")
    frames = get(robot, case, "frames_in_frame_placements")
    rows = get(robot, case, "lambda_linear_rows")
    states = []
    for s in get(robot, case, "public"):
        w = f"{robot}: public state {s.get('id')!r}"
        for key in STATE_FIELDS:
            get(w, s, key)
        for key in ["q", "qd", "qdd", "tau", "rnea_tau", "gravity_g", "coriolis_Cqd", "aba_qdd"]:
            check_shape(f"{w}.{key}", s[key], [n])
        check_shape(f"{w}.mass_matrix", s["mass_matrix"], [n, n])
        check_shape(f"{w}.ee_placement", s["ee_placement"], [4, 4])
        check_shape(f"{w}.joint_placements", s["joint_placements"], [n, 4, 4])
        check_shape(f"{w}.jacobian_lwa", s["jacobian_lwa"], [6, n])
        check_shape(f"{w}.jdot_qd_lwa", s["jdot_qd_lwa"], [6])
        if sorted(s["frame_placements"]) != sorted(frames):
            fail(w, "frame_placements names differ from frames_in_frame_placements")
        for name in frames:
            check_shape(f"{w}.frame_placements.{name}", s["frame_placements"][name], [4, 4])
        t = {key: s[key] for key in STATE_FIELDS if key not in ("frame_placements", "lambda_linear", "lambda_full")}
        t["frame_placements"] = {name: s["frame_placements"][name] for name in frames}
        ll = lambda_block(f"{w}.lambda_linear", s["lambda_linear"], len(rows), True)
        if ll["rows"] != rows:
            fail(w, f"lambda_linear.rows {ll['rows']} != lambda_linear_rows {rows}")
        t["lambda_linear"] = ll
        lf = s["lambda_full"]
        if n >= 6:
            if lf is None:
                fail(w, "lambda_full missing for a robot with 6 or more joints")
            t["lambda_full"] = lambda_block(f"{w}.lambda_full", lf, 6, False)
        else:
            t["lambda_full"] = None
        states.append(t)
    if not states:
        fail(robot, "no public states")

    sim = get(robot, case, "simulation")
    rk4 = get(f"{robot}.simulation", sim, "rk4_h1e-3")
    times = get(f"{robot}.simulation", sim, "record_times")
    for key in ["q0", "qd0", "tau"]:
        check_shape(f"{robot}.simulation.{key}", get(f"{robot}.simulation", sim, key), [n])
    for key in ["q", "qd"]:
        check_shape(f"{robot}.simulation.rk4_h1e-3.{key}", get(f"{robot}.rk4", rk4, key), [len(times), n])
    check_shape(f"{robot}.simulation.rk4_h1e-3.energy", get(f"{robot}.rk4", rk4, "energy"), [len(times)])
    simulation = {
        "q0": sim["q0"],
        "qd0": sim["qd0"],
        "tau": sim["tau"],
        "record_times": times,
        "h": get(f"{robot}.rk4", rk4, "h"),
        "steps": get(f"{robot}.rk4", rk4, "steps"),
        "q": rk4["q"],
        "qd": rk4["qd"],
        "energy0": get(f"{robot}.rk4", rk4, "energy0"),
        "energy": rk4["energy"],
    }

    gen = case.get("generator") or {}
    out = {
        "source": {
            "file": src_rel,
            "sha256": digest,
            "generator": {k: gen.get(k) for k in ("pinocchio", "date_utc", "seed")},
        },
        "imported_by": "tools/import_reference.py",
        "robot": robot,
        "dof": n,
        "gravity": get(robot, case, "gravity"),
        "ee_frame": get(robot, case, "ee_frame"),
        "frames": frames,
        "lambda_linear_rows": rows,
        "cond_max": get(robot, case, "cond_max"),
        "states": states,
        "simulation": simulation,
    }
    check_finite(robot, out)
    return out


def dumps(x, indent=0):
    """JSON with one line per list of scalars (readable diffs, exact floats)."""
    pad = " " * indent
    inner = " " * (indent + 1)
    if isinstance(x, dict):
        if not x:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {dumps(v, indent + 1)}" for k, v in x.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(x, list):
        if all(not isinstance(y, (list, dict)) for y in x):
            return "[" + ", ".join(json.dumps(y) for y in x) + "]"
        items = [inner + dumps(y, indent + 1) for y in x]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return json.dumps(x, allow_nan=False)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("robots", nargs="*", default=ROBOTS)
    ap.add_argument("--ref-dir", default=DEFAULT_REF, help="shared reference directory (holds cases/)")
    ap.add_argument("--out-dir", default=DEFAULT_OUT)
    ap.add_argument("--check", action="store_true", help="only verify that the outputs are up to date")
    args = ap.parse_args(argv)

    stale = []
    for robot in args.robots:
        src = os.path.join(args.ref_dir, "cases", f"{robot}.json")
        try:
            with open(src, "rb") as f:
                raw = f.read()
        except OSError as e:
            print(f"error: {src}: {e.strerror}", file=sys.stderr)
            return 2
        digest = hashlib.sha256(raw).hexdigest()
        try:
            case = json.loads(raw)
            fixture = trim(case, os.path.relpath(src, REPO), digest)
            text = dumps(fixture) + "\n"
        except (ValueError, ImportError_) as e:
            print(f"error: {src}: {e}", file=sys.stderr)
            return 2
        # The round trip must be exact: every float parses back bit-identical.
        if json.loads(text) != fixture:
            print(f"error: {src}: the written JSON does not parse back to the same values", file=sys.stderr)
            return 2
        dst = os.path.join(args.out_dir, f"{robot}.json")
        if args.check:
            try:
                with open(dst, encoding="utf-8") as f:
                    same = f.read() == text
            except OSError:
                same = False
            if not same:
                stale.append(dst)
            continue
        os.makedirs(args.out_dir, exist_ok=True)
        with open(dst, "w", encoding="utf-8") as f:
            f.write(text)
        print(f"{os.path.relpath(dst, REPO)}: {len(case['public'])} states, sha256 {digest[:16]}…")
    if stale:
        for dst in stale:
            print(f"out of date: {dst} (run python3 tools/import_reference.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
