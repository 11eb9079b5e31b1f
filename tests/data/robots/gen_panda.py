#!/usr/bin/env python3
"""Golden dynamics records for the Franka Panda, in the format of ur5.json / twolink.json.

Run with PyPI pin==4.1.0, example-robot-data==6.0.0 and numpy:

    python3 -m venv /tmp/venv-pin
    /tmp/venv-pin/bin/pip install pin==4.1.0 example-robot-data==6.0.0 numpy
    /tmp/venv-pin/bin/python tests/data/robots/gen_panda.py robots/panda/panda.urdf tests/data/robots/panda.json

The URDF is robots/panda_description/urdf/panda.urdf of example-robot-data 6.0.0 (committed as
robots/panda/panda.urdf). Pinocchio's convention: the two finger joints are locked at 0.0 m
(pin.buildReducedModel at the neutral configuration; their <mimic> is ignored), which folds the
hand and the fingers into the link-7 body. CI does not run this script: panda.json is committed.
"""
import json
import platform
import sys

import numpy as np
import pinocchio as pin

URDF = sys.argv[1] if len(sys.argv) > 1 else "robots/panda/panda.urdf"
OUT = sys.argv[2] if len(sys.argv) > 2 else "tests/data/robots/panda.json"
SEED = 1002
N = 64
A_MAX = 10.0
LOCKED = ["panda_finger_joint1", "panda_finger_joint2"]
LOCKED_AT = [0.0, 0.0]

full = pin.buildModelFromUrdf(URDF)
q_lock = pin.neutral(full)
for name, value in zip(LOCKED, LOCKED_AT):
    jid = full.getJointId(name)
    q_lock[full.joints[jid].idx_q] = value
model = pin.buildReducedModel(full, [full.getJointId(n) for n in LOCKED], q_lock)
data = model.createData()
armature = np.zeros(model.nv)
model.armature = armature
assert model.nq == model.nv == 7

names = [model.names[i] for i in range(1, model.njoints)]
types = [model.joints[i].shortname() for i in range(1, model.njoints)]
lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
vmax, tmax = model.velocityLimit.copy(), model.effortLimit.copy()
amax = np.full(model.nv, A_MAX)

rng = np.random.default_rng(SEED)
records = []
check = dict.fromkeys(
    ["M_symmetric_as_returned", "rnea_minus_Ma_plus_h", "h_at_v0_minus_g", "aba_minus_solve", "aba_roundtrip",
     "kinetic_minus_half_vMv"], 0.0)
for _ in range(N):
    q = rng.uniform(lo, hi)
    v = rng.uniform(-vmax, vmax)
    a = rng.uniform(-amax, amax)
    tau = rng.uniform(-tmax, tmax)
    data.M[:, :] = 0.0
    M_raw = pin.crba(model, data, q).copy()
    check["M_symmetric_as_returned"] = max(check["M_symmetric_as_returned"], float(np.abs(M_raw - M_raw.T).max()))
    M = np.triu(M_raw) + np.triu(M_raw, 1).T
    h = pin.nonLinearEffects(model, data, q, v).copy()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    rnea = pin.rnea(model, data, q, v, a).copy()
    aba = pin.aba(model, data, q, v, tau).copy()
    kinetic = float(pin.computeKineticEnergy(model, data, q, v))
    potential = float(pin.computePotentialEnergy(model, data, q))
    kinetic_bodies = kinetic - 0.5 * float(np.sum(armature * v * v))
    hv0 = pin.nonLinearEffects(model, data, q, np.zeros(model.nv))
    check["rnea_minus_Ma_plus_h"] = max(check["rnea_minus_Ma_plus_h"], float(np.abs(rnea - (M @ a + h)).max()))
    check["h_at_v0_minus_g"] = max(check["h_at_v0_minus_g"], float(np.abs(hv0 - g).max()))
    check["aba_minus_solve"] = max(check["aba_minus_solve"], float(np.abs(aba - np.linalg.solve(M, tau - h)).max()))
    check["aba_roundtrip"] = max(check["aba_roundtrip"], float(np.abs(M @ aba + h - tau).max()))
    check["kinetic_minus_half_vMv"] = max(check["kinetic_minus_half_vMv"], abs(kinetic - 0.5 * float(v @ M @ v)))
    records.append({
        "q": q.tolist(), "v": v.tolist(), "a": a.tolist(), "tau": tau.tolist(),
        "M": M.tolist(), "h": h.tolist(), "g": g.tolist(), "rnea": rnea.tolist(), "aba": aba.tolist(),
        "kinetic": kinetic, "potential": potential, "kinetic_bodies": kinetic_bodies,
    })

doc = {
    "robot": "panda",
    "urdf": "panda.urdf",
    "notes": "The 7 revolute arm joints of example-robot-data 6.0.0 panda.urdf; panda_finger_joint1/2 (prismatic) "
             "locked at 0.0 m with pin.buildReducedModel (Pinocchio's convention; <mimic> ignored), so hand and "
             "fingers fold into the link-7 body; fixed joints (panda_joint8, panda_hand_joint, panda_hand_tcp_joint) "
             "merged by Pinocchio. panda_link0 is fixed to the world and does not enter the dynamics or the energies.",
    "generator": "gen_panda.py",
    "pinocchio_version": pin.__version__,
    "numpy_version": np.__version__,
    "python_version": platform.python_version(),
    "nq": int(model.nq),
    "nv": int(model.nv),
    "joint_names": names,
    "joint_types": types,
    "locked_joints": LOCKED,
    "locked_positions": LOCKED_AT,
    "gravity": model.gravity.linear.tolist(),
    "armature": armature.tolist(),
    "units": "SI: rad, rad/s, rad/s^2, N m, kg m^2, J",
    "conventions": "q, v, a, tau, h, g, rnea, aba are ordered as joint_names (URDF chain order, base to tip). M is "
                   "row-major, M[i][j]. h = C(q,v) v + g(q) (pin.nonLinearEffects: Coriolis+centrifugal+gravity; no "
                   "friction, no damping). g = pin.computeGeneralizedGravity (the torque that holds the arm: "
                   "rnea(q,0,0)). rnea = M a + h. aba = M^-1 (tau - h). M from pin.crba, symmetrised from its upper "
                   "triangle. kinetic = pin.computeKineticEnergy = 0.5 v^T M v (bodies + 0.5 sum(armature v^2)); "
                   "kinetic_bodies = kinetic - 0.5 sum(armature v^2) (computed here, bodies only; equals kinetic when "
                   "armature is zero). potential = pin.computePotentialEnergy = -sum_i m_i gravity . c_i over moving "
                   "bodies, zero at the world origin (bodies fixed to the world are not counted).",
    "sampling": {
        "rng": "numpy.random.default_rng(seed) (PCG64)",
        "seed": SEED,
        "n": N,
        "order": "per record: q = rng.uniform(q_lower, q_upper); v = rng.uniform(-v_max, v_max); "
                 "a = rng.uniform(-a_max, a_max); tau = rng.uniform(-tau_max, tau_max)",
        "q_lower": lo.tolist(), "q_upper": hi.tolist(), "v_max": vmax.tolist(), "a_max": amax.tolist(),
        "tau_max": tmax.tolist(),
        "source": "q/v/tau limits are the URDF <limit lower/upper/velocity/effort>",
    },
    "self_check_max_abs": check,
    "records": records,
}
with open(OUT, "w") as f:
    json.dump(doc, f, indent=1)
    f.write("\n")
print(f"wrote {OUT}: {N} records, joints {names}, self-check {check}")
