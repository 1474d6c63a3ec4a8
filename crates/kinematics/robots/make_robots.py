#!/usr/bin/env python3
"""Writes the project's own robot descriptions (run from this folder; no dependencies).

nestdex_hand_right.urdf: a 20-DoF five-finger right hand, 5 fingers x 4 joints in the Wuji Hand's
order (MCP flexion, abduction, PIP, DIP), thumb first, with the Wuji Hand's published joint limits
and phalanx proportions. Palm frame: fingertips along +z, thumb side +y, flexion towards +x (the
frame of the recorded landmark CSV).

nestdex_arm.urdf: a 7-DoF arm (alternating z / y axes, Franka-like proportions) ending in a
`flange` link on which the hand mounts.
"""

FINGERS = [
    # name, MCP position in the palm (m), splay about x (rad), proximal/middle/distal lengths (m)
    ("index", (0.000, 0.029, 0.092), -0.08, (0.0440, 0.0295, 0.0267)),
    ("middle", (0.000, 0.008, 0.095), 0.00, (0.0440, 0.0295, 0.0267)),
    ("ring", (0.000, -0.013, 0.089), 0.07, (0.0420, 0.0280, 0.0260)),
    ("little", (0.000, -0.033, 0.078), 0.14, (0.0360, 0.0240, 0.0230)),
]
# Limits (rad) in the Wuji Hand's order; fingers 2-5 share theirs, the thumb has its own.
FINGER_LIMITS = [(-0.16, 1.56), (-0.37, 0.37), (-0.47, 1.55), (-0.47, 1.57)]
THUMB_LIMITS = [(0.0475, 1.6033), (-0.1387, 0.9324), (-0.4642, 1.5623), (-0.4699, 1.5568)]
EFFORT = [0.6, 0.18, 0.22, 0.2]  # N·m, per joint role
JOINT_ROLES = ["mcp", "abd", "pip", "dip"]


def inertial(mass):
    i = mass * 1e-5
    return (f'<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="{i:.3e}" ixy="0" ixz="0" iyy="{i:.3e}" iyz="0" izz="{i:.3e}"/></inertial>')


def link(name, mass=0.01, capsule=None):
    geo = ""
    if capsule:
        length, radius = capsule
        geo = (f'<collision><origin xyz="0 0 {length / 2:.4f}" rpy="0 0 0"/>'
               f'<geometry><cylinder radius="{radius}" length="{length:.4f}"/></geometry></collision>')
    return f'  <link name="{name}">{inertial(mass)}{geo}</link>'


def joint(name, parent, child, xyz, rpy=(0, 0, 0), axis=None, limits=None, effort=1.0, kind="revolute"):
    s = f'  <joint name="{name}" type="{kind}">\n'
    s += f'    <origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>\n'
    s += f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
    if axis:
        s += f'    <axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>\n'
    if limits:
        s += f'    <limit lower="{limits[0]}" upper="{limits[1]}" effort="{effort}" velocity="6.0"/>\n'
    return s + "  </joint>"


def finger(out, name, base_xyz, base_rpy, lengths, limits):
    l1, l2, l3 = lengths
    out.append(link(f"{name}_link1", 0.004))
    out.append(link(f"{name}_link2", 0.025, (l1, 0.009)))
    out.append(link(f"{name}_link3", 0.016, (l2, 0.008)))
    out.append(link(f"{name}_link4", 0.016, (l3, 0.0075)))
    out.append(link(f"{name}_tip", 0.001))
    out.append(joint(f"{name}_mcp", "palm", f"{name}_link1", base_xyz, base_rpy, (0, 1, 0), limits[0], EFFORT[0]))
    out.append(joint(f"{name}_abd", f"{name}_link1", f"{name}_link2", (0, 0, 0.004), (0, 0, 0), (1, 0, 0), limits[1], EFFORT[1]))
    out.append(joint(f"{name}_pip", f"{name}_link2", f"{name}_link3", (0, 0, l1), (0, 0, 0), (0, 1, 0), limits[2], EFFORT[2]))
    out.append(joint(f"{name}_dip", f"{name}_link3", f"{name}_link4", (0, 0, l2), (0, 0, 0), (0, 1, 0), limits[3], EFFORT[3]))
    out.append(joint(f"{name}_tip_fixed", f"{name}_link4", f"{name}_tip", (0, 0, l3), kind="fixed"))


def hand():
    out = ['<?xml version="1.0"?>',
           "<!-- Written for NestDex by crates/kinematics/robots/make_robots.py; Apache-2.0. -->",
           '<robot name="nestdex_hand_right">']
    out.append(link("palm", 0.17))
    # Thumb: base beside the index MCP, tilted towards +y; lengths as the Wuji thumb.
    finger(out, "thumb", (0.012, 0.022, 0.030), (-0.95, 0.0, 0.0), (0.0347, 0.0295, 0.0313), THUMB_LIMITS)
    for name, xyz, splay, lengths in FINGERS:
        finger(out, name, xyz, (splay, 0.0, 0.0), lengths, FINGER_LIMITS)
    out.append("</robot>")
    return "\n".join(out) + "\n"


ARM = [
    # name, origin xyz in parent, axis, limits (rad), effort (N·m)
    ("arm_joint1", (0, 0, 0.15), (0, 0, 1), (-2.8973, 2.8973), 87),
    ("arm_joint2", (0, 0, 0.18), (0, 1, 0), (-1.7628, 1.7628), 87),
    ("arm_joint3", (0, 0, 0.16), (0, 0, 1), (-2.8973, 2.8973), 87),
    ("arm_joint4", (0.0, 0, 0.16), (0, 1, 0), (-3.0718, -0.0698), 87),
    ("arm_joint5", (0, 0, 0.14), (0, 0, 1), (-2.8973, 2.8973), 12),
    ("arm_joint6", (0, 0, 0.14), (0, 1, 0), (-0.0175, 3.7525), 12),
    ("arm_joint7", (0, 0, 0.08), (0, 0, 1), (-2.8973, 2.8973), 12),
]


def arm():
    out = ['<?xml version="1.0"?>',
           "<!-- Written for NestDex by crates/kinematics/robots/make_robots.py; Apache-2.0. -->",
           '<robot name="nestdex_arm">', link("base", 4.0)]
    parent = "base"
    for i, (name, xyz, axis, lim, eff) in enumerate(ARM):
        child = f"arm_link{i + 1}"
        out.append(link(child, 2.0, (xyz[2], 0.05)))
        out.append(joint(name, parent, child, xyz, (0, 0, 0), axis, lim, eff))
        parent = child
    out.append(link("flange", 0.1))
    out.append(joint("flange_fixed", parent, "flange", (0, 0, 0.06), kind="fixed"))
    out.append("</robot>")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    with open("nestdex_hand_right.urdf", "w") as f:
        f.write(hand())
    with open("nestdex_arm.urdf", "w") as f:
        f.write(arm())
