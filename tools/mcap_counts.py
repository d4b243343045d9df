#!/usr/bin/env python3
"""Open a torqueloop log with the standard Python readers and print per-channel counts.

A user-facing example: nothing here knows torqueloop's code; it uses the
`mcap` and `mcap-ros2-support` packages, exactly as any ROS 2 tool would.

    tools/mcap_counts.py runs/panda_opspace_circle.mcap

Without `--no-venv` the script creates (once) a virtual environment in
`.venv-mcap/` next to this file, installs the two packages from PyPI into it
and re-runs itself there, so it needs only Python 3 on the machine.

Prints, per topic: message count, schema, first/last log time [s], and the
decoded first message's fields; then the metadata record names. Files
without a summary (a killed recorder) are read up to the last readable
record. Exit code 1 if no message could be decoded, or if a topic named
with `--require TOPIC` (repeatable) has no decoded message:

    tools/mcap_counts.py run.mcap --require /scene/markers --require /tf
"""

import argparse
import os
import subprocess
import sys
import venv

HERE = os.path.dirname(os.path.abspath(__file__))
VENV = os.path.join(HERE, ".venv-mcap")
PACKAGES = ["mcap>=1.1", "mcap-ros2-support>=0.5"]


def ensure_venv():
    """Re-run inside a venv that has the packages (created on first use)."""
    py = os.path.join(VENV, "bin", "python")
    if os.path.abspath(sys.prefix) == os.path.abspath(VENV):
        return
    if not os.path.exists(py):
        print(f"creating {VENV} and installing {' '.join(PACKAGES)} ...", file=sys.stderr)
        venv.EnvBuilder(with_pip=True).create(VENV)
        subprocess.check_call([py, "-m", "pip", "install", "-q", *PACKAGES])
    os.execv(py, [py, os.path.abspath(__file__), *sys.argv[1:]])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="an MCAP file written by torqueloop")
    ap.add_argument("--no-venv", action="store_true", help="use the current interpreter's packages")
    ap.add_argument("--require", action="append", default=[], metavar="TOPIC",
                    help="fail unless messages of TOPIC decode (repeatable)")
    args = ap.parse_args()
    if not os.path.isfile(args.log):
        print(f"{args.log}: no such file", file=sys.stderr)
        return 2
    if not args.no_venv:
        ensure_venv()

    from mcap.reader import make_reader, NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    counts, schemas, first, last, samples = {}, {}, {}, {}, {}
    decoded = 0
    truncated = None
    with open(args.log, "rb") as f:
        # NonSeekingReader streams the data section: it works for finalized
        # files and for files without a summary alike.
        reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        try:
            for schema, channel, message, ros_msg in reader.iter_decoded_messages():
                t = channel.topic
                counts[t] = counts.get(t, 0) + 1
                schemas[t] = schema.name if schema else "?"
                first.setdefault(t, message.log_time)
                last[t] = message.log_time
                samples.setdefault(t, ros_msg)
                decoded += 1
        except Exception as e:  # a file cut by a crash ends mid-record
            truncated = f"{type(e).__name__}: {e}"

    print(f"{args.log}: {decoded} messages on {len(counts)} channels")
    width = max((len(t) for t in counts), default=5)
    print(f"{'topic':<{width}}  {'count':>8}  {'first [s]':>10}  {'last [s]':>10}  schema")
    for t in sorted(counts):
        print(f"{t:<{width}}  {counts[t]:>8}  {first[t] / 1e9:>10.4f}  {last[t] / 1e9:>10.4f}  {schemas[t]}")
    for t in sorted(samples):
        m = samples[t]
        fields = ", ".join(f"{k}" for k in getattr(m, "__slots__", [])) or type(m).__name__
        print(f"  {t}: {fields}")
    if truncated:
        print(f"note: the file ends early (no summary?), read up to the last complete record ({truncated})")
    else:
        with open(args.log, "rb") as f:
            try:
                summary = make_reader(f).get_summary()
                names = sorted({m.name for m in summary.metadata_indexes}) if summary else []
                print("metadata:", ", ".join(names) if names else "(none)")
            except Exception as e:
                print(f"metadata: unreadable summary ({e})")
    missing = [t for t in args.require if counts.get(t, 0) == 0]
    if missing:
        why = f" (reading stopped: {truncated})" if truncated else ""
        print(f"error: no decoded message on {', '.join(missing)}{why}", file=sys.stderr)
        return 1
    return 0 if decoded else 1


if __name__ == "__main__":
    sys.exit(main())
