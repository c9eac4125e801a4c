# driver_node parameters (the defaults of reach_nnmpc/interfaces.py; test/test_interfaces.py checks they agree).
# `/**/driver_node:` matches the node in any namespace (docs/ros2.md §1.1).
/**/driver_node:
  ros__parameters:
    port: /dev/ttyUSB0
    baud: 115200
    rate_hz: 20.0
    joints: [axis_e, axis_d, axis_c, axis_b]   # effort command order; axis_a (jaws) is reported, not controlled
    publish_jaws: true
    command_timeout: 0.25        # s without an effort command -> safe_action; also the oldest usable state
    max_state_age: 0.1           # s; /diagnostics WARN for older states (ERROR beyond command_timeout)
    command_sync: immediate      # immediate: sent on arrival, in the same cycle | cycle: at the next cycle (one period late)
    safe_action: hold            # hold | disable | zero_current
    reply_timeout: 0.035         # s to wait for the 15 replies of one cycle
    capture_serial: false        # publish raw bytes on ~/serial/rx, ~/serial/tx (for replay)
    diagnostics_period: 1.0      # s between /diagnostics
    autostart: true              # configure and activate at start (false: wait for a lifecycle manager)
    # Per-joint torque<->current constants in `joints` order; empty = datasheet defaults (arm.py):
    # mA = torque / (kt * gear_ratio * efficiency) * 1000, clamped to +-current_limit_ma.
    kt: []
    gear_ratio: []
    efficiency: []
    current_limit_ma: []
