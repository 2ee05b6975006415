#!/usr/bin/env python3
"""Generate the URDF models of the suite (deterministically).

Running this script rewrites every model below from the numbers in this file:

    config/robots/iiwa_platform.urdf    two KUKA LBR iiwa 14 R820 arms with suction pads
    config/robots/biped.urdf            a 12-dof biped (floating base: the root link `pelvis`)
    config/objects/stick.urdf           a 1 m stick (free object)
    config/environment/floor.urdf       the floor (top face at z = 0)
    config/environment/table.urdf       a table (top face at z = 0.75)

The committed URDFs must equal this script's output: `generate_models.py --check` exits 1
(and names the stale files) when they do not.

Collision convention of the suite (docs/contracts.md): a URDF <cylinder> collision element is
read as a CAPSULE of the same radius and cylinder length (half-spheres added at both ends, so its
total extent along its axis is length + 2 * radius); <box> and <sphere> are read as they are.
Visual elements mirror the collisions (a capsule is drawn as a cylinder plus two spheres).

Plain Python (standard library only).
"""

import argparse
import os
import sys

import math

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.dirname(HERE)

DEG = math.pi / 180.0


# --------------------------------------------------------------------------------------------
# Formatting helpers
# --------------------------------------------------------------------------------------------

def num(x):
    """A number as short, deterministic text (9 significant digits, no '-0')."""
    x = float(x)
    if abs(x) < 1e-12:
        x = 0.0
    s = "%.9g" % x
    if s == "-0":
        s = "0"
    return s


def vec(v):
    return " ".join(num(a) for a in v)


def origin(xyz=(0, 0, 0), rpy=(0, 0, 0)):
    return '<origin xyz="%s" rpy="%s"/>' % (vec(xyz), vec(rpy))


# --------------------------------------------------------------------------------------------
# Inertia of simple solids (about the centre of mass, principal axes = link axes)
# --------------------------------------------------------------------------------------------

def inertia_box(m, sx, sy, sz):
    return (m * (sy ** 2 + sz ** 2) / 12.0,
            m * (sx ** 2 + sz ** 2) / 12.0,
            m * (sx ** 2 + sy ** 2) / 12.0)


def inertia_cylinder_z(m, r, length):
    """Solid cylinder of radius r and length `length` along z."""
    ixx = m * (3.0 * r ** 2 + length ** 2) / 12.0
    return (ixx, ixx, 0.5 * m * r ** 2)


def inertia_sphere(m, r):
    i = 0.4 * m * r ** 2
    return (i, i, i)


# --------------------------------------------------------------------------------------------
# Geometry: each shape knows how to write its collision and visual elements
# --------------------------------------------------------------------------------------------

class Capsule:
    """A capsule whose axis runs from z0 to z1 along the link's z (written as a <cylinder>)."""

    def __init__(self, radius, z0, z1, xy=(0.0, 0.0)):
        assert z1 >= z0
        self.r, self.z0, self.z1, self.xy = radius, z0, z1, xy

    def collision(self):
        zc = 0.5 * (self.z0 + self.z1)
        return ['<collision>',
                '  ' + origin((self.xy[0], self.xy[1], zc)),
                '  <geometry><cylinder radius="%s" length="%s"/></geometry>'
                % (num(self.r), num(self.z1 - self.z0)),
                '</collision>']

    def visual(self, material):
        zc = 0.5 * (self.z0 + self.z1)
        out = ['<visual>',
               '  ' + origin((self.xy[0], self.xy[1], zc)),
               '  <geometry><cylinder radius="%s" length="%s"/></geometry>'
               % (num(self.r), num(self.z1 - self.z0)),
               '  <material name="%s"/>' % material,
               '</visual>']
        for z in (self.z0, self.z1):
            out += ['<visual>',
                    '  ' + origin((self.xy[0], self.xy[1], z)),
                    '  <geometry><sphere radius="%s"/></geometry>' % num(self.r),
                    '  <material name="%s"/>' % material,
                    '</visual>']
        return out


class Box:
    def __init__(self, size, xyz=(0.0, 0.0, 0.0)):
        self.size, self.xyz = size, xyz

    def _elem(self, tag, material=None):
        out = ['<%s>' % tag,
               '  ' + origin(self.xyz),
               '  <geometry><box size="%s"/></geometry>' % vec(self.size)]
        if material:
            out.append('  <material name="%s"/>' % material)
        out.append('</%s>' % tag)
        return out

    def collision(self):
        return self._elem('collision')

    def visual(self, material):
        return self._elem('visual', material)


def indent(lines, n):
    return [(' ' * n + line) if line else line for line in lines]


def link_xml(name, mass, com, inertia, shapes=(), material="grey", comment=None):
    lines = []
    if comment:
        lines += ['<!-- %s -->' % c for c in comment]
    lines.append('<link name="%s">' % name)
    ixx, iyy, izz = inertia
    lines += ['  <inertial>',
              '    ' + origin(com),
              '    <mass value="%s"/>' % num(mass),
              '    <inertia ixx="%s" ixy="0" ixz="0" iyy="%s" iyz="0" izz="%s"/>'
              % (num(ixx), num(iyy), num(izz)),
              '  </inertial>']
    for s in shapes:
        lines += indent(s.visual(material), 2)
    for s in shapes:
        lines += indent(s.collision(), 2)
    lines.append('</link>')
    return lines


def joint_xml(name, jtype, parent, child, xyz=(0, 0, 0), rpy=(0, 0, 0), axis=None,
              lower=None, upper=None, effort=None, velocity=None):
    lines = ['<joint name="%s" type="%s">' % (name, jtype),
             '  <parent link="%s"/>' % parent,
             '  <child link="%s"/>' % child,
             '  ' + origin(xyz, rpy)]
    if axis is not None:
        lines.append('  <axis xyz="%s"/>' % vec(axis))
    if jtype == 'revolute':
        lines.append('  <limit lower="%s" upper="%s" effort="%s" velocity="%s"/>'
                     % (num(lower), num(upper), num(effort), num(velocity)))
    lines.append('</joint>')
    return lines


MATERIALS = {
    'orange': (1.0, 0.45, 0.0, 1.0),
    'grey': (0.6, 0.6, 0.6, 1.0),
    'dark': (0.25, 0.25, 0.25, 1.0),
    'white': (0.95, 0.95, 0.95, 1.0),
    'wood': (0.72, 0.53, 0.34, 1.0),
    'blue': (0.2, 0.35, 0.8, 1.0),
}


def robot_xml(name, header, body, materials):
    lines = ['<?xml version="1.0"?>',
             '<!-- GENERATED by config/robots/generate_models.py: do not edit by hand. -->']
    lines += ['<!-- %s -->' % h if h else '<!-- -->' for h in header]
    lines.append('<robot name="%s">' % name)
    for m in materials:
        lines += ['  <material name="%s"><color rgba="%s"/></material>' % (m, vec(MATERIALS[m]))]
    lines += indent(body, 2)
    lines.append('</robot>')
    return '\n'.join(lines) + '\n'


# --------------------------------------------------------------------------------------------
# KUKA LBR iiwa 14 R820 (x2) on a plate: iiwa_platform
# --------------------------------------------------------------------------------------------

# Heights of the joint axes above link0 in the zero configuration (arm straight up), KUKA data:
# A1 0.1575, A2 0.36, A3 0.5645, A4 0.78, A5 0.9645, A6 1.18, A7 1.261, flange 1.306.
IIWA_HEIGHTS = [0.1575, 0.36, 0.5645, 0.78, 0.9645, 1.18, 1.261, 1.306]
IIWA_AXES = [(0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1)]
IIWA_LIMITS_DEG = [170, 120, 170, 120, 170, 120, 175]
IIWA_EFFORT = [320, 320, 176, 176, 110, 40, 40]                 # N m
IIWA_VELOCITY_DEG = [85, 85, 100, 75, 130, 135, 135]           # deg/s
# Masses (kg): link0 .. link7, pad. Total 30.0 kg per arm (the iiwa 14 weighs about 30 kg).
IIWA_MASSES = [6.0, 5.2, 5.2, 4.0, 3.6, 2.4, 2.5, 0.6]
PAD_MASS = 0.5
# Capsule radii of link0 .. link6 (m), tapering along the arm.
IIWA_RADII = [0.07, 0.07, 0.07, 0.065, 0.065, 0.06, 0.055]
PAD_SIZE = (0.06, 0.06, 0.02)     # suction pad, outer face = contact surface at z = 0.02
LINK7_BOX = (0.06, 0.06, 0.03)    # flange disc, z in [0.015, 0.045] of link7
LINK6_TOP_CLEARANCE = 0.025       # link6 capsule ends this far below the pad's inner face
ARM_Y = 0.8                         # arms 1.6 m apart: see config/scenarios/seed_s2_two_platforms.yaml
BASE_SIZE = (0.3, 1.8, 0.05)
BASE_MASS = 10.0


def iiwa_arm(p, y):
    h = IIWA_HEIGHTS
    seg = [h[0]] + [h[i + 1] - h[i] for i in range(7)]     # link0 .. link7 lengths
    body = []
    # link frames: link0 at the mounting plane, link i (1..7) at joint Ai, pad at the flange.
    for i in range(8):
        name = '%slink%d' % (p, i)
        L, m = seg[i], IIWA_MASSES[i]
        if i == 0:
            r = IIWA_RADII[0]
            shapes = [Capsule(r, r, L)]                    # from the plate up to A1 (+ r)
            inertia = inertia_cylinder_z(m, r, L)
            comment = ['%s: fixed base of the arm, frame on the mounting plane' % name]
        elif i <= 5:
            r = IIWA_RADII[i]
            shapes = [Capsule(r, 0.0, L)]                  # axis from A_i to A_{i+1}
            inertia = inertia_cylinder_z(m, r, L)
            comment = ['%s: frame at A%d, capsule axis A%d..A%d' % (name, i, i, i + 1)]
        elif i == 6:
            r = IIWA_RADII[6]
            # The wrist housing: from A6 up to LINK6_TOP_CLEARANCE below the pad's inner face.
            # link7 turns about this capsule's own axis, so the capsule also stands for the
            # round body of link7 between A7 and the flange.
            top = seg[6] + seg[7] - LINK6_TOP_CLEARANCE - r
            shapes = [Capsule(r, 0.0, top)]
            inertia = inertia_cylinder_z(m, r, L)
            comment = ['%s: frame at A6; capsule (r %s) axis z 0..%s: its top is %s m below '
                       'the flange, %s m below the pad face' % (
                           name, num(r), num(top), num(seg[6] + seg[7] - top - r),
                           num(seg[6] + seg[7] + PAD_SIZE[2] - top - r))]
        else:
            # link7: the flange disc as a box (a capsule this short and wide would bulge
            # towards link5 and collide with it in every configuration).
            bz = LINK7_BOX[2]
            shapes = [Box(LINK7_BOX, (0.0, 0.0, L - 0.5 * bz))]
            inertia = inertia_cylinder_z(m, 0.045, L)
            comment = ['%s: frame at A7 (0.045 m below the flange); box = flange disc' % name]
        body += link_xml(name, m, (0, 0, 0.5 * L), inertia, shapes,
                         'grey' if i == 0 else ('dark' if i == 7 else 'orange'), comment)
        if i == 0:
            body += joint_xml('%smount' % p, 'fixed', 'base', name, xyz=(0, y, 0))
        else:
            lim = IIWA_LIMITS_DEG[i - 1] * DEG
            body += joint_xml('%sa%d' % (p, i), 'revolute', '%slink%d' % (p, i - 1), name,
                              xyz=(0, 0, seg[i - 1]), axis=IIWA_AXES[i - 1],
                              lower=-lim, upper=lim, effort=IIWA_EFFORT[i - 1],
                              velocity=IIWA_VELOCITY_DEG[i - 1] * DEG)
    # pad
    sx, sy, sz = PAD_SIZE
    body += link_xml('%spad' % p, PAD_MASS, (0, 0, 0.5 * sz), inertia_box(PAD_MASS, sx, sy, sz),
                     [Box(PAD_SIZE, (0, 0, 0.5 * sz))], 'blue',
                     ['%spad: suction pad, frame on the flange (1.306 m above link0 at q = 0), '
                      'z along the tool axis;' % p,
                      '  contact face = the box top: plane z = %s, |x| <= %s, |y| <= %s, '
                      'outward normal +z' % (num(sz), num(sx / 2), num(sy / 2))])
    body += joint_xml('%spad_joint' % p, 'fixed', '%slink7' % p, '%spad' % p,
                      xyz=(0, 0, seg[7]))
    return body


def iiwa_platform():
    header = [
        'iiwa_platform: two KUKA LBR iiwa 14 R820 arms on a plate, each with a suction pad.',
        '',
        "Frames: link `base` is the mounting plane (z up). The left arm's link0 is at",
        "(0, +%s, 0), the right arm's at (0, -%s, 0), both pointing up (+z)." % (
            num(ARM_Y), num(ARM_Y)),
        'The plate `base` is a box %s x %s x %s below z = 0 (top face at z = 0): place the'
        % tuple(num(a) for a in BASE_SIZE),
        'platform at z >= %s above a floor, or exclude base/floor, to keep them apart.'
        % num(BASE_SIZE[2]),
        '',
        'Names (prefix <p> = left_ | right_): links <p>link0 .. <p>link7, <p>pad;',
        'joints <p>mount (fixed, base -> <p>link0), <p>a1 .. <p>a7 (revolute),',
        '<p>pad_joint (fixed, <p>link7 -> <p>pad).',
        '',
        'Kinematics (KUKA data, zero configuration = arm straight up, all frames parallel):',
        'A1 0.1575, A2 0.36, A3 0.5645, A4 0.78, A5 0.9645, A6 1.18, A7 1.261 and flange',
        "1.306 m above link0. Link i's frame is at joint Ai; the flange = <p>pad frame is",
        '0.045 m above A7 (pad_joint xyz 0 0 0.045).',
        "Axes (as in KUKA's own description): A1 +z, A2 +y, A3 +z, A4 -y, A5 +z, A6 +y, A7 +z.",
        'Limits +-170, +-120, +-170, +-120, +-170, +-120, +-175 deg; effort 320, 320, 176,',
        '176, 110, 40, 40 N m; velocity 85, 85, 100, 75, 130, 135, 135 deg/s.',
        'Masses per arm (kg): link0 %s (fixed), link1..7 %s, pad %s: total %s.' % (
            num(IIWA_MASSES[0]), ', '.join(num(m) for m in IIWA_MASSES[1:]), num(PAD_MASS),
            num(sum(IIWA_MASSES) + PAD_MASS)),
        'Inertias: solid cylinders (capsule radius, segment length); COM at the middle of',
        'each link segment. Plate `base`: %s kg.' % num(BASE_MASS),
        '',
        'Collision: <cylinder> = capsule (contracts.md). One element per link, index 0:',
        'link0..link5 capsules along their segment (link0 from the plate to A1), link6 a',
        'capsule around the wrist from A6 to %s m below the pad (it also stands for the' % num(
            LINK6_TOP_CLEARANCE),
        'round body of link7, which turns about its axis), link7 a box (flange disc), pad a',
        'box. Non-adjacent links of an arm are >= 0.025 m apart at q = 0.',
        '',
        'Suction pad contact surface, in the <p>pad frame: position (0, 0, %s), identity' % num(
            PAD_SIZE[2]),
        'orientation (normal +z), half extents (%s, %s).' % (num(PAD_SIZE[0] / 2),
                                                             num(PAD_SIZE[1] / 2)),
    ]
    body = link_xml('base', BASE_MASS, (0, 0, -BASE_SIZE[2] / 2),
                    inertia_box(BASE_MASS, *BASE_SIZE),
                    [Box(BASE_SIZE, (0, 0, -BASE_SIZE[2] / 2))], 'grey',
                    ['base: mounting plate, frame on its top face'])
    body += iiwa_arm('left_', ARM_Y)
    body += iiwa_arm('right_', -ARM_Y)
    return robot_xml('iiwa_platform', header, body, ['grey', 'orange', 'dark', 'blue'])


# --------------------------------------------------------------------------------------------
# Biped
# --------------------------------------------------------------------------------------------

HIP_Y = 0.1            # hip width 0.2 m
HIP_YAW_Z = -0.02      # hip yaw joint below the pelvis frame
HIP_ROLL_Z = -0.03     # hip roll joint below the hip yaw joint (hip pitch coincides with roll)
THIGH = 0.4
SHIN = 0.4
SOLE_Z = -0.05         # sole below the ankle roll axis (foot frame)
FOOT_SIZE = (0.22, 0.12, 0.03)
PELVIS_MASS = 12.0     # pelvis + torso
LEG_MASSES = {'hip1': 0.8, 'hip2': 1.0, 'thigh': 3.8, 'shin': 2.4, 'ankle': 0.4, 'foot': 0.6}
TORSO_BOX = (0.18, 0.32, 0.45)
TORSO_BOX_Z = 0.26     # centre of the pelvis/torso box above the pelvis frame
NOMINAL_PELVIS_Z = -(HIP_YAW_Z + HIP_ROLL_Z - THIGH - SHIN + SOLE_Z)


def biped_leg(p, side):
    s = 1.0 if side == 'left' else -1.0
    m = LEG_MASSES
    body = []
    # joint limits (rad). Signs: hip pitch > 0 swings the leg backwards (flexion < 0), knee > 0
    # folds the shin backwards, ankle pitch > 0 lowers the toes; hip roll > 0 turns the leg to +y.
    hip_roll = (-0.4, 0.8) if s > 0 else (-0.8, 0.4)
    hip_yaw = (-0.8, 0.5) if s > 0 else (-0.5, 0.8)
    body += joint_xml('%ship_yaw' % p, 'revolute', 'pelvis', '%ship1' % p,
                      xyz=(0, s * HIP_Y, HIP_YAW_Z), axis=(0, 0, 1),
                      lower=hip_yaw[0], upper=hip_yaw[1], effort=150, velocity=8.0)
    body += link_xml('%ship1' % p, m['hip1'], (0, 0, HIP_ROLL_Z / 2),
                     inertia_cylinder_z(m['hip1'], 0.05, abs(HIP_ROLL_Z) + 0.05),
                     comment=['%ship1: hip yaw housing (no collision)' % p])
    body += joint_xml('%ship_roll' % p, 'revolute', '%ship1' % p, '%ship2' % p,
                      xyz=(0, 0, HIP_ROLL_Z), axis=(1, 0, 0),
                      lower=hip_roll[0], upper=hip_roll[1], effort=150, velocity=8.0)
    body += link_xml('%ship2' % p, m['hip2'], (0, 0, 0), inertia_sphere(m['hip2'], 0.05),
                     comment=['%ship2: hip roll/pitch cross (no collision)' % p])
    body += joint_xml('%ship_pitch' % p, 'revolute', '%ship2' % p, '%sthigh' % p,
                      axis=(0, 1, 0), lower=-1.9, upper=0.5, effort=150, velocity=8.0)
    body += link_xml('%sthigh' % p, m['thigh'], (0, 0, -THIGH / 2),
                     inertia_cylinder_z(m['thigh'], 0.06, THIGH),
                     [Capsule(0.06, -THIGH + 0.06, -0.06)], 'white',
                     ['%sthigh: frame at the hip pitch axis, knee at z = -%s' % (p, num(THIGH))])
    body += joint_xml('%sknee' % p, 'revolute', '%sthigh' % p, '%sshin' % p,
                      xyz=(0, 0, -THIGH), axis=(0, 1, 0), lower=0.0, upper=2.4, effort=200,
                      velocity=10.0)
    body += link_xml('%sshin' % p, m['shin'], (0, 0, -SHIN / 2),
                     inertia_cylinder_z(m['shin'], 0.05, SHIN),
                     [Capsule(0.05, -SHIN + 0.09, -0.05)], 'white',
                     ['%sshin: frame at the knee axis, ankle at z = -%s' % (p, num(SHIN))])
    body += joint_xml('%sankle_pitch' % p, 'revolute', '%sshin' % p, '%sankle' % p,
                      xyz=(0, 0, -SHIN), axis=(0, 1, 0), lower=-0.7, upper=0.9, effort=100,
                      velocity=10.0)
    body += link_xml('%sankle' % p, m['ankle'], (0, 0, 0), inertia_sphere(m['ankle'], 0.04),
                     comment=['%sankle: ankle pitch/roll cross (no collision)' % p])
    body += joint_xml('%sankle_roll' % p, 'revolute', '%sankle' % p, '%sfoot' % p,
                      axis=(1, 0, 0), lower=-0.4, upper=0.4, effort=100, velocity=10.0)
    fx, fy, fz = FOOT_SIZE
    body += link_xml('%sfoot' % p, m['foot'], (0, 0, SOLE_Z + fz / 2),
                     inertia_box(m['foot'], *FOOT_SIZE),
                     [Box(FOOT_SIZE, (0, 0, SOLE_Z + fz / 2))], 'dark',
                     ['%sfoot: frame at the ankle roll axis. Sole = bottom face of the box:' % p,
                      '  plane z = %s, |x| <= %s, |y| <= %s, outward normal -z; as a contract'
                      % (num(SOLE_Z), num(fx / 2), num(fy / 2)),
                      '  surface (normal = local +z): position (0, 0, %s), quaternion '
                      '[1, 0, 0, 0]' % num(SOLE_Z)])
    return body


def biped():
    legs_mass = 2 * sum(LEG_MASSES.values())
    header = [
        'biped: a 12-dof biped. Root link `pelvis` has no joint to the world: the scenario',
        'makes it a floating base (free flyer).',
        '',
        'Names (prefix <p> = left_ | right_): joints <p>hip_yaw (z), <p>hip_roll (x),',
        '<p>hip_pitch (y), <p>knee (y), <p>ankle_pitch (y), <p>ankle_roll (x); links',
        '<p>hip1, <p>hip2, <p>thigh, <p>shin, <p>ankle, <p>foot (the child of each joint in',
        'that order). Left leg at y = +%s, right at y = -%s (hip width %s m).' % (
            num(HIP_Y), num(HIP_Y), num(2 * HIP_Y)),
        'Hip yaw %s m below the pelvis frame, hip roll = hip pitch %s m below the yaw joint,'
        % (num(-HIP_YAW_Z), num(-HIP_ROLL_Z)),
        'thigh %s m, shin %s m, ankle pitch = ankle roll axis; sole %s m below it.' % (
            num(THIGH), num(SHIN), num(-SOLE_Z)),
        'Signs: hip pitch > 0 swings the leg backwards (flexion is < 0), knee > 0 folds the',
        'shin backwards (0 .. 2.4), ankle pitch > 0 lowers the toes, hip roll > 0 turns the',
        'leg towards +y.',
        'Torque limits: hip 150, knee 200, ankle 100 N m.',
        '',
        'NOMINAL STANDING HEIGHT: with all joints at 0, the pelvis at z = %s above the soles'
        % num(NOMINAL_PELVIS_Z),
        '(pelvis frame parallel to the world, both soles flat on z = 0).',
        '',
        'SOLE: in each <p>foot frame the sole is the plane z = %s (the box bottom),' % num(SOLE_Z),
        '|x| <= %s, |y| <= %s. As a contract surface (outward normal = local +z):' % (
            num(FOOT_SIZE[0] / 2), num(FOOT_SIZE[1] / 2)),
        'placement position (0, 0, %s), quaternion [1, 0, 0, 0] (pi about x).' % num(SOLE_Z),
        '',
        'Masses (kg): pelvis+torso %s, per leg %s (%s): total %s.' % (
            num(PELVIS_MASS), num(legs_mass / 2),
            ', '.join('%s %s' % (k, num(v)) for k, v in LEG_MASSES.items()),
            num(PELVIS_MASS + legs_mass)),
        'Collision (<cylinder> = capsule): pelvis/torso box, thigh and shin capsules, foot box.',
    ]
    body = link_xml('pelvis', PELVIS_MASS, (0, 0, TORSO_BOX_Z), inertia_box(PELVIS_MASS, *TORSO_BOX),
                    [Box(TORSO_BOX, (0, 0, TORSO_BOX_Z))], 'blue',
                    ['pelvis: root link (pelvis + torso), frame at the pelvis centre'])
    body += biped_leg('left_', 'left')
    body += biped_leg('right_', 'right')
    return robot_xml('biped', header, body, ['blue', 'white', 'dark'])


# --------------------------------------------------------------------------------------------
# Object and environment
# --------------------------------------------------------------------------------------------

STICK_SIZE = (1.0, 0.05, 0.05)
STICK_MASS = 1.0


def stick():
    header = ['stick: a free object, one link `stick`, box %s x %s x %s m (long axis = x),'
              % tuple(num(a) for a in STICK_SIZE),
              'mass %s kg, COM at the origin (the box centre). Faces: z = +-%s, y = +-%s,'
              % (num(STICK_MASS), num(STICK_SIZE[2] / 2), num(STICK_SIZE[1] / 2)),
              'x = +-%s.' % num(STICK_SIZE[0] / 2)]
    body = link_xml('stick', STICK_MASS, (0, 0, 0), inertia_box(STICK_MASS, *STICK_SIZE),
                    [Box(STICK_SIZE)], 'wood')
    return robot_xml('stick', header, body, ['wood'])


FLOOR_SIZE = (6.0, 6.0, 0.1)


def floor():
    header = ['floor: environment, one link `floor`, box %s x %s x %s with its top face at'
              % tuple(num(a) for a in FLOOR_SIZE),
              'z = 0 of the link frame. Mass/inertia are placeholders (environment).']
    body = link_xml('floor', 1.0, (0, 0, -FLOOR_SIZE[2] / 2), inertia_box(1.0, *FLOOR_SIZE),
                    [Box(FLOOR_SIZE, (0, 0, -FLOOR_SIZE[2] / 2))], 'grey')
    return robot_xml('floor', header, body, ['grey'])


TABLE_TOP = (0.8, 0.8, 0.04)
TABLE_HEIGHT = 0.75
TABLE_LEG = 0.05
TABLE_LEG_INSET = 0.05   # leg centre this far in from the top's edge


def table():
    tx, ty, tz = TABLE_TOP
    leg_h = TABLE_HEIGHT - tz
    shapes = [Box(TABLE_TOP, (0, 0, TABLE_HEIGHT - tz / 2))]
    lx, ly = tx / 2 - TABLE_LEG_INSET, ty / 2 - TABLE_LEG_INSET
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        shapes.append(Box((TABLE_LEG, TABLE_LEG, leg_h), (sx * lx, sy * ly, leg_h / 2)))
    header = ['table: environment, one link `table`, frame on the floor under the table centre.',
              'Collision element 0: top box %s x %s x %s, top face at z = %s (|x|, |y| <= %s);'
              % (num(tx), num(ty), num(tz), num(TABLE_HEIGHT), num(tx / 2)),
              'elements 1..4: legs %s x %s x %s at (+-%s, +-%s). Mass/inertia are placeholders.'
              % (num(TABLE_LEG), num(TABLE_LEG), num(leg_h), num(lx), num(ly))]
    body = link_xml('table', 10.0, (0, 0, TABLE_HEIGHT - tz / 2),
                    inertia_box(10.0, *TABLE_TOP), shapes, 'wood')
    return robot_xml('table', header, body, ['wood'])


# --------------------------------------------------------------------------------------------

OUTPUTS = {
    os.path.join('robots', 'iiwa_platform.urdf'): iiwa_platform,
    os.path.join('robots', 'biped.urdf'): biped,
    os.path.join('objects', 'stick.urdf'): stick,
    os.path.join('environment', 'floor.urdf'): floor,
    os.path.join('environment', 'table.urdf'): table,
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--check', action='store_true',
                    help='do not write; exit 1 if a committed URDF differs from the output')
    ap.add_argument('--config-dir', default=CONFIG, help='the config/ directory (default: %(default)s)')
    args = ap.parse_args(argv)
    stale = []
    for rel, make in OUTPUTS.items():
        path = os.path.join(args.config_dir, rel)
        text = make()
        if args.check:
            try:
                with open(path, encoding='utf-8') as f:
                    if f.read() != text:
                        stale.append(rel)
            except FileNotFoundError:
                stale.append(rel)
        else:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, 'w', encoding='utf-8', newline='\n') as f:
                f.write(text)
            print('wrote', path)
    if stale:
        print('stale (run config/robots/generate_models.py):', ', '.join(stale), file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
