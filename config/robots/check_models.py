#!/usr/bin/env python3
"""Load every generated model with Pinocchio (and coal) and print what the suite relies on.

    .venv/bin/python config/robots/check_models.py

Checks: each URDF loads (model + COLLISION geometry), joint/frame names, total mass, the iiwa
flange height at q = 0 (1.306 m above link0), gravity torques of the platform against the effort
limits, the biped's nominal standing height, and self-collision distances (capsule convention:
a URDF <cylinder> is a coal.Capsule of the same radius and length) at q = 0 and along single-joint
sweeps. Exits 1 on a failed check.
"""

import itertools
import os
import sys

import numpy as np
import pinocchio as pin
import coal

CONFIG = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FAIL = []


def check(cond, msg):
    print(('  ok   ' if cond else '  FAIL ') + msg)
    if not cond:
        FAIL.append(msg)


def load(rel, free=False):
    path = os.path.join(CONFIG, rel)
    model = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer()) if free else \
        pin.buildModelFromUrdf(path)
    geom = pin.buildGeomFromUrdf(model, path, pin.GeometryType.COLLISION)
    return model, geom


def capsules(geom):
    """Replace each coal.Cylinder by a coal.Capsule of the same radius and length."""
    for go in geom.geometryObjects:
        g = go.geometry
        if isinstance(g, coal.Cylinder):
            go.geometry = coal.Capsule(g.radius, 2.0 * g.halfLength)
    return geom


def summary(name, model, geom):
    data = model.createData()
    print('%s: nq %d, nv %d, total mass %.3f kg, %d collision objects'
          % (name, model.nq, model.nv, pin.computeTotalMass(model, data), geom.ngeoms))
    print('  joints:', [n for n in model.names[1:]])
    print('  frames:', [f.name for f in model.frames if f.type == pin.FrameType.BODY])
    print('  geoms :', ['%s(%s)' % (g.name, type(g.geometry).__name__)
                       for g in geom.geometryObjects])


def self_distances(model, geom, q, adjacent):
    """Minimum distance over non-adjacent link pairs of the same model."""
    data, gdata = model.createData(), pin.GeometryData(geom)
    pin.updateGeometryPlacements(model, data, geom, gdata, q)
    out = []
    for i, j in itertools.combinations(range(geom.ngeoms), 2):
        gi, gj = geom.geometryObjects[i], geom.geometryObjects[j]
        li = model.frames[gi.parentFrame].name
        lj = model.frames[gj.parentFrame].name
        if li == lj or frozenset((li, lj)) in adjacent:
            continue
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        d = coal.distance(gi.geometry, gdata.oMg[i], gj.geometry, gdata.oMg[j], req, res)
        out.append((d, li, lj))
    return sorted(out)


def adjacency(model):
    """Parent/child link pairs (through any joint, fixed ones included)."""
    adj = set()
    for f in model.frames:
        if f.type == pin.FrameType.BODY:
            parent = model.frames[f.parentFrame]           # the joint frame
            grand = model.frames[parent.parentFrame] if parent.parentFrame < len(model.frames) else None
            while grand is not None and grand.type != pin.FrameType.BODY:
                if grand.parentFrame == 0 and grand.name == 'universe':
                    break
                grand = model.frames[grand.parentFrame]
            if grand is not None and grand.type == pin.FrameType.BODY:
                adj.add(frozenset((f.name, grand.name)))
    return adj


def main():
    margin = 0.01
    # ---------------------------------------------------------------- platform
    model, geom = load('robots/iiwa_platform.urdf')
    capsules(geom)
    summary('iiwa_platform', model, geom)
    data = model.createData()
    q0 = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q0)
    for p, y in (('left_', 0.4), ('right_', -0.4)):
        l0 = data.oMf[model.getFrameId(p + 'link0')].translation
        pad = data.oMf[model.getFrameId(p + 'pad')].translation
        check(np.allclose(pad - l0, [0, 0, 1.306], atol=1e-9),
              '%s flange (pad frame) at q=0 is %s above link0 (expect [0 0 1.306])' % (p, pad - l0))
        check(np.allclose(l0, [0, y, 0]), '%slink0 at %s' % (p, l0))
    arm_mass = sum(model.inertias[model.getJointId('left_a%d' % i)].mass for i in range(1, 8))
    print('  moving mass per arm (link1..7 + pad): %.2f kg' % arm_mass)
    eff = model.effortLimit
    for qd in ([0.0, 60, 0, -90, 0, 60, 0], [0.0, 90, 0, 0, 0, 0, 0], [30, 45, 20, -60, 10, 90, 0],
               [0.0, 120, 0, -30, 0, 0, 0]):
        q = pin.neutral(model)
        for p in ('left_', 'right_'):
            for i, a in enumerate(qd):
                q[model.joints[model.getJointId('%sa%d' % (p, i + 1))].idx_q] = np.radians(a)
        g = pin.computeGeneralizedGravity(model, data, q)
        ratio = np.abs(g) / eff
        check(ratio.max() < 1.0, 'gravity torques at %s deg (left arm): %s N m, max |g|/effort %.2f'
              % (qd, np.round(g[:7], 1), ratio.max()))
    adj = adjacency(model)
    d0 = self_distances(model, geom, q0, adj)
    check(d0[0][0] > margin, 'platform q=0: min non-adjacent distance %.4f (%s, %s)' % d0[0])
    # single-joint sweeps of the left arm over its full range
    for i in range(1, 8):
        jid = model.getJointId('left_a%d' % i)
        lo, hi = model.lowerPositionLimit[jid - 1], model.upperPositionLimit[jid - 1]
        worst = (np.inf, '', '', 0.0)
        free_range = [None, None]
        for a in np.linspace(lo, hi, 121):
            q = pin.neutral(model)
            q[model.joints[jid].idx_q] = a
            d = self_distances(model, geom, q, adj)[0]
            if d[0] < worst[0]:
                worst = (d[0], d[1], d[2], np.degrees(a))
            if d[0] > margin:
                free_range[0] = a if free_range[0] is None else free_range[0]
                free_range[1] = a
        print('  sweep left_a%d over its range: min distance %.4f (%s, %s) at %.0f deg; '
              'distance > margin on [%.0f, %.0f] deg'
              % ((i,) + worst + tuple(np.degrees(free_range))))
    # ---------------------------------------------------------------- biped
    model, geom = load('robots/biped.urdf')
    summary('biped (fixed root)', model, geom)
    model, geom = load('robots/biped.urdf', free=True)
    capsules(geom)
    summary('biped (free flyer)', model, geom)
    data = model.createData()
    q = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q)
    for p in ('left_', 'right_'):
        foot = data.oMf[model.getFrameId(p + 'foot')]
        sole = foot.act(np.array([0, 0, -0.05]))
        check(abs(sole[2] + 0.9) < 1e-9, '%ssole centre at q=0, pelvis at origin: %s '
              '(pelvis nominal height 0.9)' % (p, sole))
    print('  effort limits:', dict(zip(model.names[2:], model.effortLimit[6:])))
    adj = adjacency(model)
    d0 = self_distances(model, geom, q, adj)
    check(d0[0][0] > margin, 'biped q=0: min non-adjacent distance %.4f (%s, %s)' % d0[0])
    for jn in ('left_hip_yaw', 'left_hip_roll', 'left_hip_pitch', 'left_knee', 'left_ankle_pitch',
               'left_ankle_roll'):
        jid = model.getJointId(jn)
        iq = model.joints[jid].idx_q
        worst = (np.inf, '', '', 0.0)
        for a in np.linspace(model.lowerPositionLimit[iq], model.upperPositionLimit[iq], 61):
            qq = q.copy()
            qq[iq] = a
            d = self_distances(model, geom, qq, adj)[0]
            if d[0] < worst[0]:
                worst = (d[0], d[1], d[2], a)
        print('  sweep %s: min distance %.4f (%s, %s) at %.2f rad' % ((jn,) + worst))
    # ---------------------------------------------------------------- object, environment
    for rel in ('objects/stick.urdf', 'environment/floor.urdf', 'environment/table.urdf'):
        model, geom = load(rel)
        summary(rel, model, geom)
    model, geom = load('objects/stick.urdf', free=True)
    summary('stick (free flyer)', model, geom)
    print('stick inertia:\n', model.inertias[1])
    if FAIL:
        print('%d check(s) failed' % len(FAIL))
        return 1
    print('all checks passed')
    return 0


if __name__ == '__main__':
    sys.exit(main())
