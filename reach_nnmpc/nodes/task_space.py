"""nnmpc_node's task-space interfaces: goal points, joint trajectories, markers, and the reference it tracks.

:class:`TaskSpace` owns the node's ``~/goal_point`` and ``~/joint_trajectory`` subscriptions and its ``~/markers``,
``~/active_reference`` and ``~/solve_ms`` publishers (the node's ``base_frame``, ``markers_period``); the functions
below convert messages to the ROS-free types (reach_nnmpc.kinematics, reach_nnmpc.trajectory) and back.

- :func:`markers`: ``~/markers`` (visualization_msgs/MarkerArray in the base frame): the arm's links from forward
  kinematics of the measured pose (``arm``, ``joints``), the tool's path over the predicted horizon (``plan``), the
  reference's tool path over the horizon when it moves (``reference``), the target point (``target``).
- :func:`trajectory_reference`: ``~/joint_trajectory`` (trajectory_msgs/JointTrajectory) → the reference over time.
- :func:`goal_reference`: ``~/goal_point`` (geometry_msgs/PointStamped in the base frame) → joint angles by
  inverse kinematics nearest the current pose.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, PointStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from reach_nnmpc.arm import CONTROLLED_JOINTS
from reach_nnmpc.interfaces import ACTIVE_REFERENCE, GOAL_POINT, JOINT_TRAJECTORY, MARKERS, SOLVE_MS
from reach_nnmpc.kinematics import arm_points, inverse_kinematics, tool_position
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import MPCResult
from reach_nnmpc.nodes.params import ParameterError
from reach_nnmpc.trajectory import JointTrajectoryReference, TrajectoryError

FloatArray = npt.NDArray[np.float64]

LINK_DIAMETER = 0.04  # m, the links' 20 mm radius (docs/kinematics.md §3)
MARKER_LIFETIME_S = 1.0  # a marker not refreshed within this vanishes (a stopped node leaves no ghost arm)


def _color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=r, g=g, b=b, a=a)


def _marker(kind: int, ns: str, frame: str, stamp: Time, points: FloatArray, scale: float,
            color: ColorRGBA) -> Marker:
    marker = Marker(ns=ns, id=0, type=kind, action=Marker.ADD, color=color,
                    lifetime=Duration(sec=int(MARKER_LIFETIME_S), nanosec=0))
    marker.header.frame_id = frame
    marker.header.stamp = stamp
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = scale
    marker.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points]
    return marker


def markers(frame: str, stamp: Time, q: FloatArray, plan_q: FloatArray | None, target: FloatArray | None,
            reference_q: FloatArray | None = None) -> MarkerArray:
    """The marker array for the measured pose ``q`` (E, D, C, B), the predicted joint positions ``plan_q``
    (N × 4, from the measured state), the target tool point, and the reference's joint positions over the
    horizon (N × 4, drawn when given)."""
    points = arm_points(q)
    out = [
        _marker(Marker.LINE_STRIP, "arm", frame, stamp, points, LINK_DIAMETER, _color(0.55, 0.57, 0.6)),
        _marker(Marker.SPHERE_LIST, "joints", frame, stamp, points[1:5], LINK_DIAMETER * 1.2,
                _color(0.2, 0.2, 0.22)),
    ]
    if plan_q is not None and len(plan_q):
        path = np.vstack([points[-1], *(tool_position(x) for x in plan_q)])
        out.append(_marker(Marker.LINE_STRIP, "plan", frame, stamp, path, 0.006, _color(1.0, 0.5, 0.05)))
    if reference_q is not None and len(reference_q):
        path = np.vstack([tool_position(x) for x in reference_q])
        out.append(_marker(Marker.LINE_STRIP, "reference", frame, stamp, path, 0.004, _color(0.1, 0.45, 1.0)))
    if target is not None:
        out.append(_marker(Marker.SPHERE_LIST, "target", frame, stamp, np.asarray(target).reshape(1, 3), 0.02,
                           _color(0.1, 0.8, 0.2, 0.8)))
    return MarkerArray(markers=out)


def _seconds(duration: Duration) -> float:
    return float(duration.sec) + float(duration.nanosec) * 1e-9


def trajectory_reference(msg: JointTrajectory, joints: Sequence[str], now: float,
                         current: FloatArray | None) -> JointTrajectoryReference:
    """The trajectory for ``joints`` (by name, any order in the message). ``now``: this node's clock [s], the start
    when the header stamp is zero; ``current``: the measured position (the start of a trajectory whose first point is
    later than t = 0). Raises ``TrajectoryError`` with the reason."""
    index = {name: i for i, name in enumerate(msg.joint_names)}
    missing = [j for j in joints if j not in index]
    if missing:
        raise TrajectoryError(f"trajectory lacks joints {missing} (has {list(msg.joint_names)})")
    if not msg.points:
        raise TrajectoryError("trajectory has no points")
    columns = [index[j] for j in joints]
    width = len(msg.joint_names)
    positions, velocities = [], []
    with_velocities = all(len(p.velocities) for p in msg.points)
    for k, point in enumerate(msg.points):
        if len(point.positions) != width or (with_velocities and len(point.velocities) != width):
            raise TrajectoryError(f"point {k} has {len(point.positions)} positions for {width} joints")
        positions.append([point.positions[c] for c in columns])
        if with_velocities:
            velocities.append([point.velocities[c] for c in columns])
    stamp = float(msg.header.stamp.sec) + float(msg.header.stamp.nanosec) * 1e-9
    start = now if stamp == 0.0 else stamp
    times = [_seconds(p.time_from_start) for p in msg.points]
    return JointTrajectoryReference.from_points(start, times, positions, velocities if with_velocities else None,
                                                current=current)


def goal_reference(msg: PointStamped, base_frame: str, current: FloatArray) -> FloatArray:
    """Joint angles E, D, C, B that put the tool at the goal point, nearest ``current``. A point in another frame
    (there is no tf here) or one the arm cannot reach raises ``ValueError`` with the reason."""
    if msg.header.frame_id not in ("", base_frame):
        raise ValueError(f"goal point in frame {msg.header.frame_id!r}: give it in {base_frame!r} (the arm's base)")
    point = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=np.float64)
    return inverse_kinematics(point, current).q


class TaskSpace:
    """The task-space side of nnmpc_node. ``set_reference(position, velocity)`` changes the node's reference."""

    def __init__(self, node: Node, joints: Sequence[str], config: MPCConfig,
                 set_reference: Callable[[FloatArray, FloatArray | None], None], base_frame: str,
                 markers_period: float) -> None:
        if not markers_period >= 0:
            raise ParameterError(f"parameter 'markers_period' must be >= 0, got {markers_period}")
        if not base_frame:
            raise ParameterError("parameter 'base_frame' must name the arm's base frame")
        self.node = node
        self.joints = tuple(joints)
        self.config = config
        self.base_frame = base_frame
        self.markers_period = float(markers_period)
        self.set_reference = set_reference
        self.trajectory: JointTrajectoryReference | None = None
        self._trajectory_is_new = False
        self.last_q: FloatArray | None = None
        self._last_markers: float | None = None
        self.kinematic = self.joints == CONTROLLED_JOINTS  # goals and markers need the four arm joints
        self.markers_pub = node.create_publisher(MarkerArray, MARKERS, 10)
        self.active_reference_pub = node.create_publisher(JointState, ACTIVE_REFERENCE, 10)
        self.solve_ms_pub = node.create_publisher(Float64, SOLVE_MS, 10)
        node.create_subscription(PointStamped, GOAL_POINT, self.on_goal_point, 10)
        node.create_subscription(JointTrajectory, JOINT_TRAJECTORY, self.on_joint_trajectory, 10)

    def clock_s(self) -> float:
        return float(self.node.get_clock().now().nanoseconds) * 1e-9

    def on_goal_point(self, msg: PointStamped) -> None:
        point = (msg.point.x, msg.point.y, msg.point.z)
        log = self.node.get_logger()
        if not self.kinematic:
            log.warning(f"goal point ignored: joints {list(self.joints)} are not {list(CONTROLLED_JOINTS)}")
            return
        if self.last_q is None:
            log.warning(f"goal point {point} ignored: no joint state yet")
            return
        try:
            reference = goal_reference(msg, self.base_frame, self.last_q)
        except ValueError as exc:
            log.warning(f"goal point rejected, the arm keeps its reference: {exc}")
            return
        self.trajectory = None
        self.set_reference(reference, None)
        log.info(f"goal point {point} -> reference {np.round(reference, 4).tolist()} rad")

    def on_joint_trajectory(self, msg: JointTrajectory) -> None:
        try:
            trajectory = trajectory_reference(msg, self.joints, self.clock_s(), self.last_q)
        except TrajectoryError as exc:
            self.node.get_logger().warning(f"joint trajectory rejected, the arm keeps its reference: {exc}")
            return
        self.trajectory = trajectory
        self._trajectory_is_new = True
        self.set_reference(*trajectory.sample(self.clock_s()))

    def reference_rows(self) -> tuple[FloatArray, FloatArray, bool]:
        """The trajectory at now, now + dt, … (1 + delay_steps + horizon rows: the controller's per-period
        reference), its velocities, and whether the trajectory is new since the last call (the controller then
        restarts its integral)."""
        assert self.trajectory is not None
        rows = 1 + self.config.delay_steps + self.config.horizon
        position, velocity = self.trajectory.sample(self.clock_s() + self.config.dt * np.arange(rows))
        new, self._trajectory_is_new = self._trajectory_is_new, False
        return position, velocity, new

    def publish(self, q: FloatArray, reference: FloatArray, velocity: FloatArray | None, res: MPCResult,
                stamp: Time, planned: bool) -> None:
        """After each solve: the reference it used, its solve time, and (every ``markers_period``) the markers."""
        n = len(self.joints)
        message = JointState(name=list(self.joints), position=[float(v) for v in reference],
                             velocity=[float(v) for v in (velocity if velocity is not None else np.zeros(n))])
        message.header.stamp = stamp
        self.active_reference_pub.publish(message)
        self.solve_ms_pub.publish(Float64(data=float(res.solve_ms)))
        now = self.clock_s()
        due = self._last_markers is None or now - self._last_markers >= self.markers_period
        if not (self.kinematic and self.markers_period > 0 and due):
            return
        self._last_markers = now
        plan_q = None
        if planned:  # from the measured state: the delay steps, then the plan's rollout
            states = res.predicted if res.delay_states is None else np.vstack([res.delay_states[:-1], res.predicted])
            plan_q = states[1:, :n]  # the measured state is the arm's own TCP, drawn first
        reference_q = None
        if self.trajectory is not None:
            steps = self.config.horizon + self.config.delay_steps
            reference_q = self.trajectory.horizon(now, self.config.dt, steps)[0]
        self.markers_pub.publish(markers(self.base_frame, self.node.get_clock().now().to_msg(), q, plan_q,
                                         tool_position(reference), reference_q))
