#!/usr/bin/env python3
"""Why the plant missed commands in a realtime run: attribute every missed
command of an MCAP log to the plant or to the controller.

    tools/.venv-mcap/bin/python tools/miss_causes.py RUN.mcap [--window-us 10]

(the venv is the one `tools/test.sh` creates for its MCAP check: `mcap`,
`mcap-ros2-support`). A tick `s` misses when the command answering state
`s − 1` is not there when it integrates. From `/timing/plant` and
`/timing/controller` each miss is put in one class:

* plant late: tick `s` woke less than `--window-us` after state `s − 1` was
  published (the plant woke late or caught up after a stall): no controller
  could have answered in time;
* controller skipped the state: no command answers `s − 1` at all (the
  controller answered a newer state: it was late by more than a period);
* controller late: it answered `s − 1`, but after the tick.

Prints the counts and their share of all ticks (docs/PERFORMANCE.md, the
20 kHz loop).
"""

import argparse
import collections

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mcap")
    ap.add_argument("--window-us", type=float, default=10.0)
    a = ap.parse_args()
    plant, ctrl = {}, {}
    with open(a.mcap, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, d in r.iter_decoded_messages(topics=["/timing/plant", "/timing/controller"]):
            if ch.topic == "/timing/plant":
                plant[d.seq] = d
            else:
                ctrl[d.answers_seq] = d
    ticks = sum(1 for s in plant if s > 0)
    missed = sorted(s for s, d in plant.items() if s > 0 and d.missed)
    causes = collections.Counter()
    for s in missed:
        c = ctrl.get(s - 1)
        published = c.state_published_ns if c else plant[s - 1].done_ns
        if (plant[s].woken_ns - published) / 1e3 < a.window_us:
            causes["plant late"] += 1
        elif c is None:
            causes["controller skipped the state"] += 1
        else:
            causes["controller late"] += 1
    share = lambda n: f"{100 * n / ticks:.3f} %" if ticks else "-"
    print(f"{a.mcap}: {ticks} ticks, {len(missed)} missed ({share(len(missed))})")
    for k in ("plant late", "controller skipped the state", "controller late"):
        print(f"  {k}: {causes[k]} ({share(causes[k])} of the ticks)")


if __name__ == "__main__":
    main()
