"""Build a Pinocchio model from a URDF with the wheel's own parser (the Python
binding of pinocchio::urdf::buildModelFromXML) and save it as a Boost text
archive, for bench.cpp's `native` variant (which links no libpinocchio; see
README.md).

Usage: python make_model.py URDF OUT_TXT
"""

import re
import sys

import pinocchio as pin


def main() -> None:
    src, dst = sys.argv[1], sys.argv[2]
    with open(src) as f:
        xml = f.read()
    # Same stripping as bench.cpp: the project's <torqueloop .../> extension element.
    xml = re.sub(r"<torqueloop\b[^>]*/>", "", xml)
    xml = re.sub(r"<torqueloop\b[^>]*>[\s\S]*?</torqueloop>", "", xml)
    model = pin.buildModelFromXML(xml)
    model.saveToText(dst)
    check = pin.Model()
    check.loadFromText(dst)
    if not check == model:
        sys.exit(f"{dst}: text archive does not round-trip")


if __name__ == "__main__":
    main()
