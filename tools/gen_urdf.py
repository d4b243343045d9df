#!/usr/bin/env python3
"""Write configs/robots/<robot>.urdf from the shared reference data.

The reference file ../shared/reference/robots/<robot>.json holds, under
"urdf_chain", the raw URDF tree of the robot (root link, then every joint
depth-first with its origin, axis, limits and the child link's inertial).
This script turns that tree back into a minimal URDF (links with inertials,
joints; no meshes) so the project's configs are generated, not copied.

Numbers are written with Python's repr (shortest string that round-trips to
the same double), so the URDF carries exactly the reference values.
"child_inertial.inertia_com" is already rotated into the child link frame;
when the original inertial origin had a rotation ("urdf_inertial_rpy" not
zero) the rotation is written back and the inertia un-rotated
(I_origin = R^T I_link R), so a loader that applies the URDF rule
I_link = R I_origin R^T recovers the reference matrix.

Usage: python3 tools/gen_urdf.py [robot ...]   (default: all four robots)
       [--ref-dir DIR] [--out-dir DIR]
Standard library only.
"""

import argparse
import json
import math
import os
import sys
from xml.sax.saxutils import quoteattr

ROBOTS = ["planar2r", "panda", "ur5", "puma560"]

# torqueloop URDF extensions per robot (other URDF readers ignore unknown
# elements, as they do <gazebo>): published data that our loader would
# otherwise reject, kept as is so the model matches the reference.
EXTENSIONS = {
    "puma560": [
        "<!-- link3's published inertia (Armstrong et al. 1986, as in Corke's toolbox) violates the"
        " triangle inequality: Ixx + Izz = 0.0785 < Iyy = 0.086. Accept it as is. -->",
        '<torqueloop skip_triangle_inequality="true"/>',
    ],
}
HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def num(x):
    """Full-precision decimal text of a float (repr round-trips exactly)."""
    x = float(x)
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0.0:
        return "0"  # also turns -0.0 into 0
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def vec(v):
    return " ".join(num(x) for x in v)


def rpy_matrix(rpy):
    """URDF convention R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr = math.cos(r), math.sin(r)
    cp, sp = math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def inertial_xml(inertial, indent):
    """<inertial> of a link, or None when the link has none."""
    if inertial is None:
        return None
    rpy = inertial.get("urdf_inertial_rpy")
    if rpy is None:  # the original link had no <inertial> element
        return None
    inertia = inertial["inertia_com"]
    if any(v != 0.0 for v in rpy):
        r = rpy_matrix(rpy)
        inertia = matmul(matmul(transpose(r), inertia), r)
    i = inertia
    pad = " " * indent
    return "\n".join(
        [
            f"{pad}<inertial>",
            f'{pad}  <origin xyz="{vec(inertial["com"])}" rpy="{vec(rpy)}"/>',
            f'{pad}  <mass value="{num(inertial["mass"])}"/>',
            f'{pad}  <inertia ixx="{num(i[0][0])}" ixy="{num(i[0][1])}" ixz="{num(i[0][2])}"'
            f' iyy="{num(i[1][1])}" iyz="{num(i[1][2])}" izz="{num(i[2][2])}"/>',
            f"{pad}</inertial>",
        ]
    )


def link_xml(name, inertial):
    body = inertial_xml(inertial, 4)
    if body is None:
        return f"  <link name={quoteattr(name)}/>"
    return f"  <link name={quoteattr(name)}>\n{body}\n  </link>"


def joint_xml(j):
    out = [f"  <joint name={quoteattr(j['name'])} type={quoteattr(j['type'])}>"]
    o = j["origin"]
    out.append(f'    <origin xyz="{vec(o["xyz"])}" rpy="{vec(o["rpy"])}"/>')
    out.append(f"    <parent link={quoteattr(j['parent_link'])}/>")
    out.append(f"    <child link={quoteattr(j['child_link'])}/>")
    if j["type"] != "fixed":
        out.append(f'    <axis xyz="{vec(j["axis"])}"/>')
    lim = j.get("limit")
    if lim is not None:
        attrs = []
        for key in ("lower", "upper", "effort", "velocity"):
            if key in ("lower", "upper") and j["type"] == "continuous":
                continue
            if key in lim and lim[key] is not None and math.isfinite(lim[key]):
                attrs.append(f'{key}="{num(lim[key])}"')
        out.append(f"    <limit {' '.join(attrs)}/>")
    dyn = j.get("dynamics")
    if dyn:
        out.append(
            f'    <dynamics damping="{num(dyn.get("damping", 0.0))}" friction="{num(dyn.get("friction", 0.0))}"/>'
        )
    out.append("  </joint>")
    return "\n".join(out)


def generate(ref):
    chain = ref["urdf_chain"]
    name = ref["name"]
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- GENERATED by tools/gen_urdf.py from ../shared/reference/robots/{name}.json"
        " (urdf_chain); do not edit by hand. -->",
        f"<!-- source: {ref['source'].replace('--', '-')} -->" if ref.get("source") else None,
        f"<robot name={quoteattr(name)}>",
    ]
    lines += ["  " + e for e in EXTENSIONS.get(name, [])]
    lines.append(link_xml(chain["root_link"], chain.get("root_link_inertial")))
    # Links follow the depth-first joint order: each child link is written
    # just before the joint that creates it.
    for j in chain["joints"]:
        lines.append(link_xml(j["child_link"], j.get("child_inertial")))
        lines.append(joint_xml(j))
    lines.append("</robot>")
    return "\n".join(line for line in lines if line is not None) + "\n"


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("robots", nargs="*", default=ROBOTS)
    ap.add_argument("--ref-dir", default=os.path.join(REPO, "..", "shared", "reference", "robots"))
    ap.add_argument("--out-dir", default=os.path.join(REPO, "configs", "robots"))
    args = ap.parse_args(argv)
    os.makedirs(args.out_dir, exist_ok=True)
    for robot in args.robots:
        src = os.path.join(args.ref_dir, robot + ".json")
        with open(src, encoding="utf-8") as f:
            ref = json.load(f)
        # root_link_inertial has no urdf_inertial_rpy in some files: keep it
        # when it carries mass or inertia (it is ignored by loaders anyway).
        root = ref["urdf_chain"].get("root_link_inertial")
        if root is not None and "urdf_inertial_rpy" not in root:
            nonzero = root["mass"] != 0.0 or any(v != 0.0 for row in root["inertia_com"] for v in row)
            root["urdf_inertial_rpy"] = [0.0, 0.0, 0.0] if nonzero else None
        out = os.path.join(args.out_dir, robot + ".urdf")
        with open(out, "w", encoding="utf-8") as f:
            f.write(generate(ref))
        print(f"wrote {os.path.relpath(out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
