#!/usr/bin/env python3
"""Check the shipped Foxglove layouts against Foxglove's own panel types.

    tools/foxglove/check_layouts.py [LAYOUT.json ...]   (default: both shipped)

The `foxglove-sdk` package (PyPI, the same 0.30.3 as the Rust crate the live
view serves with) carries `foxglove.layouts`: typed classes for every panel's
configuration, generated from the Foxglove app's own panel schemas. This
script reads each panel of a layout file (the app's export format:
`configById`, `layout`), finds its panel type's configuration class
(`3D!robot` → ThreeDeeConfig, `Plot!q` → PlotConfig, …) and checks the
configuration against it, recursively: every key is one the class writes,
every value has the declared type (numbers, strings, enumerations such as
`legendDisplay` or `followMode`, tuples such as a camera target, nested
settings such as plot series or 3D layers, including the constant
discriminators like `"layerId": "foxglove.Grid"`). It also checks that the
panel arrangement (`layout`) and `configById` name the same panels.

It catches what tests/layouts.rs (topics, fields, joint indices) does not: a
misspelled or misplaced setting, which the app silently ignores. It does not
render anything; nobody here has opened the layouts in the Foxglove app.

`foxglovePanelTitle` (the app's title of any panel, kept inside the
configuration in the export format) is the one key not in the classes.

Like tools/live_client.py it creates (once) `tools/.venv-mcap/` with its
packages and re-runs itself there. Exit code 1 on any error, listing each
with its path (`3D!robot.layers.grid: … has no key 'frameLocked'`).
"""

import dataclasses
import json
import os
import sys
import types
import typing

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
import live_client  # noqa: E402  (its venv)

SDK = "foxglove-sdk==0.30.3"
SHIPPED = [os.path.join(HERE, "torqueloop.json"), os.path.join(HERE, "torqueloop-replay.json")]
# Panel ids of the export format whose prefix is not the SDK's panelType.
LEGACY_IDS = {"3D": "ThreeDee"}
# Keys of any panel's configuration in the export format.
PANEL_KEYS = {"foxglovePanelTitle"}


class Checker:
    def __init__(self, fl):
        self.fl = fl
        self.ns = vars(fl)
        self.panels = {}
        for name in dir(fl):
            c = getattr(fl, name)
            if (isinstance(c, type) and name.endswith("Panel") and name != "Panel"
                    and dataclasses.is_dataclass(c)):
                self.panels[c()._to_dict()["panelType"]] = typing.get_type_hints(c, self.ns)["config"]

    def json_fields(self, cls):
        """JSON key → type of a layout class, read from its own `_to_dict`
        (fields set to markers; a key written with a fixed value becomes a
        Literal of that value)."""

        class Marker:
            def __init__(self, name):
                self.name = name

        hints = typing.get_type_hints(cls, self.ns)
        obj = cls(**{f.name: Marker(f.name) for f in dataclasses.fields(cls)})
        return {
            k: hints[v.name] if isinstance(v, Marker) else typing.Literal[v]
            for k, v in obj._to_dict().items()
        }

    def check(self, v, tp, path, errs):
        if isinstance(tp, typing.ForwardRef):
            tp = eval(tp.__forward_arg__, self.ns)
        if tp is typing.Any:
            return
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if origin in (typing.Union, types.UnionType):
            if v is not None:
                args = tuple(a for a in args if a is not type(None))
            trials = []
            for a in args:
                e = []
                self.check(v, a, path, e)
                if not e:
                    return
                trials.append(e)
            # The member that fits best (fewest errors) explains the misfit.
            errs.extend(min(trials, key=len) if trials else [f"{path}: no type"])
        elif tp is type(None):
            if v is not None:
                errs.append(f"{path}: {v!r} is not null")
        elif origin is typing.Literal:
            if v not in args:
                errs.append(f"{path}: {v!r} is not one of {list(args)}")
        elif tp is bool:
            if not isinstance(v, bool):
                errs.append(f"{path}: {v!r} is not a boolean")
        elif tp in (float, int):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                errs.append(f"{path}: {v!r} is not a number")
        elif tp is str:
            if not isinstance(v, str):
                errs.append(f"{path}: {v!r} is not a string")
        elif origin is tuple:
            if not isinstance(v, list) or len(v) != len(args):
                errs.append(f"{path}: {v!r} is not a list of {len(args)}")
            else:
                for i, (x, a) in enumerate(zip(v, args)):
                    self.check(x, a, f"{path}[{i}]", errs)
        elif origin is list:
            if not isinstance(v, list):
                errs.append(f"{path}: {v!r} is not a list")
            else:
                for i, x in enumerate(v):
                    self.check(x, args[0], f"{path}[{i}]", errs)
        elif origin is dict:
            if not isinstance(v, dict):
                errs.append(f"{path}: {v!r} is not an object")
            else:
                for k, x in v.items():
                    self.check(x, args[1], f"{path}.{k}", errs)
        elif isinstance(tp, type) and dataclasses.is_dataclass(tp):
            if not isinstance(v, dict):
                errs.append(f"{path}: {v!r} is not an object ({tp.__name__})")
                return
            fields = self.json_fields(tp)
            for k, x in v.items():
                if k not in fields:
                    errs.append(f"{path}: {tp.__name__} has no key {k!r}")
                else:
                    self.check(x, fields[k], f"{path}.{k}", errs)
        else:
            errs.append(f"{path}: the checker does not know the type {tp}")

    def layout(self, layout):
        errs = []
        for pid, cfg in layout["configById"].items():
            kind = pid.split("!")[0]
            kind = LEGACY_IDS.get(kind, kind)
            if kind not in self.panels:
                errs.append(f"{pid}: Foxglove has no panel type {kind!r}")
                continue
            cfg = {k: v for k, v in cfg.items() if k not in PANEL_KEYS}
            self.check(cfg, self.panels[kind], pid, errs)

        def leaves(node):
            if isinstance(node, str):
                return [node]
            return leaves(node["first"]) + leaves(node["second"])

        placed = leaves(layout["layout"])
        for pid in sorted(set(placed) ^ set(layout["configById"])):
            where = "configured but not placed" if pid in layout["configById"] else "placed but not configured"
            errs.append(f"{pid}: {where}")
        return errs


def main():
    live_client.ensure_venv(os.path.abspath(__file__), [*live_client.PACKAGES, SDK],
                            ("websockets", "mcap_ros2", "foxglove.layouts"))
    import foxglove.layouts as fl

    checker = Checker(fl)
    bad = False
    for path in sys.argv[1:] or SHIPPED:
        layout = json.load(open(path))
        errs = checker.layout(layout)
        print(f"{path}: {len(layout['configById'])} panels, {len(errs)} errors (foxglove.layouts of {SDK})")
        for e in errs:
            print(f"  {e}")
        bad |= bool(errs)
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
