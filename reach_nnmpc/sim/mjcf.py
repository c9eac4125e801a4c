"""The MJCF model of the Reach Alpha 5, built from :class:`~reach_nnmpc.sim.params.ArmParams` (+ a payload).

Structure: a fixed base (DS link 0, DH frame {0}; the mount rotates it), then bodies ``link_e``, ``link_d``,
``link_c``, ``link_b`` with hinge joints ``axis_e``, ``axis_d``, ``axis_c``, ``axis_b`` about each body's z axis.
Each body frame is the datasheet's inertial frame of that link (docs/physics.md §2.1): the frame after the
``Rz(θ + offset)`` of DH row k, so a child body sits at ``Tz(d)·Tx(a)·Rx(α)·Rz(offset_child)`` in its parent and
the hinge angle *is* the firmware's θ (§1.2). The jaws are **fixed**: DS link 4 already includes the closed
jaws' mass, the 0–15 mm opening barely moves mass, and a light sliding body would only stiffen the integration;
the jaw device is emulated kinematically (:mod:`reach_nnmpc.sim.jaws`).

How water is applied (docs/physics.md §3.1; "§" below means that page):

* **Buoyancy**, ρ·V·g upward at each link's COB (DS Table 3, §2.2), costs nothing per step: each link carries a welded
  child body ``<link>_cob`` at the COB with a tiny mass ε and ``gravcomp = ρV/ε`` (MuJoCo's gravity compensation,
  which may exceed 1 and then pushes up). The parent's own inertial is reduced by ε and shifted so that mass, COM
  and inertia of the pair equal the datasheet's exactly. The force lands in ``qfrc_gravcomp`` (part of
  ``qfrc_passive``), so the static holding torque is ``qfrc_bias − qfrc_gravcomp`` at q̇ = 0. Gravity compensation
  acts against ``opt.gravity`` whatever its direction, so buoyancy turns and scales with it when the simulator
  moves the base (``sim/base_motion.py``).
* **Added inertia** of the water about each joint (§3.2) is added to the joint armature (a constant,
  arm-extended estimate).
* **Joint friction**: viscous Fv as joint ``damping`` (integrated implicitly by ``implicitfast``), Coulomb Fc as
  ``frictionloss`` (MuJoCo's dry-friction constraint, which also gives static friction).
* **Quadratic drag** τ = −k_q·|q̇|·q̇ (strip theory, §3.2) is not expressible in MJCF; the arm applies it each
  physics step as a joint torque (``qfrc_applied``), together with the motor torque.
* **Payload**: a welded body ``payload`` at the payload COM with mass m + m_added and
  ``gravcomp = (m_added + ρV)/(m + m_added)``: the added mass adds inertia but no weight, buoyancy acts at the COM.
  Its quadratic drag −½ρ·Cd·A·|v|·v is applied by the arm through ``xfrc_applied``.

Limits are ``limited="true"`` hard stops at the position limits (§1.4 via arm.py), with a stiff
constraint (time constant 2 steps) so that full torque cannot push through them. Contacts are disabled: the arm has
no other collision source in this model.
"""

from __future__ import annotations

import math

import numpy as np

from reach_nnmpc.arm import CONTROLLED_JOINTS
from reach_nnmpc.kinematics import DH_ROWS, TCP_DISTANCE
from reach_nnmpc.sim.params import ArmParams
from reach_nnmpc.sim.payloads import Payload

LINK_BODIES: tuple[str, ...] = ("link_e", "link_d", "link_c", "link_b")
"""Body names of the moving links, in joint order E, D, C, B."""
JOINT_NAMES: tuple[str, ...] = CONTROLLED_JOINTS
PAYLOAD_BODY = "payload"
TCP_SITE = "tcp"  # TCP frame of payloads.py (z out of the jaws)
DH_END_SITE = "dh_end"  # the DH end frame, after row 4 (for the FK check)

BUOYANCY_POINT_MASS = 1e-3
"""ε [kg] of each COB body; compensated exactly in the parent, so its value only sets gravcomp = ρV/ε."""
_TINY_INERTIA = 1e-12  # kg·m²: point-like bodies still get a (negligible) positive inertia

_QUAT_TCP_IN_B = (0.0, 1.0, 0.0, 0.0)  # Rx(π): TCP z = −z of link B (out of the jaws), TCP y = −y of link B


def _quat_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def _qx(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0)


def _qz(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def _fmt(values: tuple[float, ...] | list[float] | np.ndarray) -> str:
    return " ".join(f"{float(v):.10g}" for v in values)


def _skew_parallel(r: np.ndarray) -> np.ndarray:
    """S(r) = |r|²·1 − r·rᵀ: the parallel-axis term per unit mass."""
    return float(r @ r) * np.eye(3) - np.outer(r, r)


def tcp_point_in_link_b(offset_tcp: tuple[float, float, float]) -> np.ndarray:
    """A point given in the TCP frame, in link B's body frame (the TCP sits at z = −180 mm, §1.2)."""
    x, y, z = offset_tcp
    return np.array([x, -y, -TCP_DISTANCE - z])


def _inertial_xml(mass: float, com: np.ndarray, tensor: np.ndarray) -> str:
    # MJCF fullinertia order: M11 M22 M33 M12 M13 M23 of the physical tensor (checked against mj_fullM).
    full = (tensor[0, 0], tensor[1, 1], tensor[2, 2], tensor[0, 1], tensor[0, 2], tensor[1, 2])
    return f'<inertial pos="{_fmt(com)}" mass="{mass:.10g}" fullinertia="{_fmt(full)}"/>'


def _link_inertials(params: ArmParams, index: int) -> tuple[str, str]:
    """The link's own inertial and its COB body, together exactly the datasheet's mass, COM and inertia."""
    mass = params.link_mass[index]
    com = np.asarray(params.link_com[index], dtype=float)
    cob = np.asarray(params.link_cob[index], dtype=float)
    tensor = ArmParams.inertia_tensor(params.link_inertia[index])
    eps = BUOYANCY_POINT_MASS
    main_mass = mass - eps
    main_com = (mass * com - eps * cob) / main_mass
    main_tensor = tensor - main_mass * _skew_parallel(main_com - com) - eps * _skew_parallel(cob - com)
    buoyant_mass = params.water_density * params.link_volume[index]
    gravcomp = buoyant_mass / eps
    body = LINK_BODIES[index]
    cob_xml = (
        f'<body name="{body}_cob" pos="{_fmt(cob)}" gravcomp="{gravcomp:.10g}">'
        f'<inertial pos="0 0 0" mass="{eps:.10g}" diaginertia="{_fmt([_TINY_INERTIA] * 3)}"/></body>'
    )
    return _inertial_xml(main_mass, main_com, main_tensor), cob_xml


def _payload_xml(params: ArmParams, payload: Payload) -> str:
    pos = tcp_point_in_link_b(payload.com_offset)
    xx, yy, zz, xy, xz, yz = payload.inertia
    tensor = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], dtype=float) + _TINY_INERTIA * np.eye(3)
    mass = payload.mass + payload.added_mass
    gravcomp = (payload.added_mass + params.water_density * payload.volume) / mass
    size = max(0.01, min(0.05, 0.5 * math.sqrt(max(payload.drag_area, 1e-6))))
    return (
        f'<body name="{PAYLOAD_BODY}" pos="{_fmt(pos)}" quat="{_fmt(_QUAT_TCP_IN_B)}" gravcomp="{gravcomp:.10g}">'
        + _inertial_xml(mass, np.zeros(3), tensor)
        + f'<geom type="sphere" size="{size:.4g}" rgba="0.8 0.5 0.1 1"/></body>'
    )


def build_mjcf(params: ArmParams, payload: Payload | None = None) -> str:
    """The MJCF XML of the arm with ``payload`` (None = empty jaws)."""
    dh = DH_ROWS
    # geometry of each link from its joint to the next one (visual only, 20 mm radius: URDF collision, §1.3)
    visual_to = [
        (dh[0][2], 0.0, dh[0][0]),
        (dh[1][2], 0.0, dh[1][0]),
        (dh[2][2], 0.0, dh[2][0]),
        (0.0, 0.0, dh[3][0]),
    ]
    armature = params.total_armature
    mount_quat = (1.0, 0.0, 0.0, 0.0) if params.mount == "upright" else (0.0, 1.0, 0.0, 0.0)  # inverted: Rx(π)
    timeconst = 2.0 * params.timestep  # stiffest stable limit constraint (MuJoCo: >= 2 timesteps)

    def link_xml(index: int, inner: str) -> str:
        if index == 0:
            pos: tuple[float, ...] = (0.0, 0.0, 0.0)
            quat = _qz(dh[0][1])
        else:
            d, _, a, alpha = dh[index - 1]
            pos = (a, 0.0, d)
            quat = _quat_mul(_qx(alpha), _qz(dh[index][1]))
        main_inertial, cob_body = _link_inertials(params, index)
        joint = (
            f'<joint name="{JOINT_NAMES[index]}" type="hinge" axis="0 0 1" limited="true" '
            f'range="{params.position_min[index]:.10g} {params.position_max[index]:.10g}" '
            f'armature="{armature[index]:.10g}" damping="{params.viscous_friction[index]:.10g}" '
            f'frictionloss="{params.coulomb_friction[index]:.10g}" solreflimit="{timeconst:.6g} 1"/>'
        )
        geom = f'<geom type="capsule" size="0.02" fromto="0 0 0 {_fmt(visual_to[index])}"/>'
        return (
            f'<body name="{LINK_BODIES[index]}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">'
            f"{joint}{main_inertial}{cob_body}{geom}{inner}</body>"
        )

    d3 = dh[3][0]
    end_quat = _quat_mul(_qx(dh[3][3]), _qz(dh[4][1]))  # Rx(α3)·Rz(offset4): the DH end frame in link B
    wrist_inner = (
        f'<site name="{DH_END_SITE}" pos="0 0 {d3:.10g}" quat="{_fmt(end_quat)}" size="0.005"/>'
        f'<site name="{TCP_SITE}" pos="0 0 {-TCP_DISTANCE:.10g}" quat="{_fmt(_QUAT_TCP_IN_B)}" size="0.005"/>'
        f'<geom type="box" size="0.004 0.012 0.02" pos="0.012 0 {-TCP_DISTANCE + 0.02:.6g}" rgba="0.3 0.3 0.3 1"/>'
        f'<geom type="box" size="0.004 0.012 0.02" pos="-0.012 0 {-TCP_DISTANCE + 0.02:.6g}" rgba="0.3 0.3 0.3 1"/>'
    )
    if payload is not None:
        wrist_inner += _payload_xml(params, payload)
    chain = wrist_inner
    for index in (3, 2, 1, 0):
        chain = link_xml(index, chain)

    base_tensor = ArmParams.inertia_tensor(params.base_inertia)
    base = (
        f'<body name="base_link" quat="{_fmt(mount_quat)}">'
        + _inertial_xml(params.base_mass, np.asarray(params.base_com), base_tensor)
        + '<geom type="capsule" size="0.02" fromto="-0.105 0 0 0 0 0"/>'
        + chain
        + "</body>"
    )
    return (
        '<mujoco model="reach_alpha5_underwater">'
        '<compiler angle="radian" autolimits="true"/>'
        f'<option timestep="{params.timestep:.10g}" integrator="implicitfast" '
        f'gravity="0 0 {-params.gravity:.10g}" density="0" viscosity="0">'
        '<flag contact="disable"/></option>'
        '<default><geom contype="0" conaffinity="0" group="1" rgba="0.15 0.15 0.15 1"/></default>'
        '<worldbody><light pos="0 0 1.5" dir="0 0 -1"/>'
        f"{base}</worldbody></mujoco>"
    )
