# nnmpc_node parameters (reach_nnmpc/nodes/nnmpc_node.py). Empty lists keep MPCConfig's tuned defaults
# (reach_nnmpc/mpc/config.py), which are repeated here for reference (test/test_interfaces.py checks they agree).
/**/nnmpc_node:
  ros__parameters:
    model_path: ""                  # "" = the packaged model of `mount` (reach_nnmpc/data/default_model[_inverted].npz)
    mount: upright                  # upright | inverted (base roll π): the packaged model and the PID's feed-forward
    joints: [axis_e, axis_d, axis_c, axis_b]
    horizon: 7
    dt: 0.05                        # s; must equal the model's dt
    q1: [929.5, 370.2, 304.6, 303.4]  # position error weight
    q2: [14.12, 21.76, 7.822, 12.0] # velocity error weight
    r: [0.6, 1.0, 1.563, 23.03]     # command change weight (D raised 3x: it hunted in the ROS loop)
    p: [307.9, 263.0, 1333.8, 60.0] # integral-of-error weight (B lowered 4x with the torque offset on)
    u_min: [-6.0, -6.0, -6.0, -0.55]  # N·m, inside the driver's current clamp (±9.07 / ±1.42 N·m)
    u_max: [6.0, 6.0, 6.0, 0.55]
    solver: sqp                     # sqp (Gauss-Newton SQP) | cobyla (NLopt LN_COBYLA) | slsqp (exact gradients)
    max_evals: 110
    max_solve_ms: 18.0              # wall-time cut-off per solve
    rhobeg: 1.5                     # COBYLA initial step, in the cobyla_scaling variables
    cobyla_scaling: hessian         # COBYLA variables: hessian (Gauss-Newton curvature) | box (v = u/u_max)
    xtol: 0.001
    blocks: [1, 2, 4]               # move blocking (sum = horizon); [] = MPCConfig default
    model_correction: 0.5           # offset-free velocity correction, 0 = off (not in the paper)
    torque_integral_gain: [0.0, 0.0, 60.0, 20.0]  # N·m/(rad·s): pushes a joint resting off target through its
                                    # static friction (not in the paper; 0 = off), unknown to the model
    torque_integral_limit: [2.0, 2.0, 2.0, 0.4]   # N·m
    torque_integral_deadband: 0.005 # rad: no push closer than this to the target (stick-slip hunting)
    torque_integral_speed: 0.05     # rad/s: only a joint at rest is pushed
    delay_steps: 1                  # command delay compensated [periods]: 1 = driver command_sync: cycle (default),
                                    # 0 = command_sync: immediate
    delay_fraction: 0.0             # with delay_steps 0: lag of the same-cycle command [periods] (bench_latency.py)
    controller: nnmpc               # nnmpc | pid (the baseline, mpc/pid.py, gains in reach_nnmpc/data/pid.yaml)
    adaptation: false               # on-line weight adaptation (reach_nnmpc/mpc/adaptation.py)
    state_timeout: 0.25             # s; older / later states are not commanded on (driver then holds position)
    reference: []                   # initial reference [rad]; empty = hold the first measured position
    diagnostics_period: 1.0
    base_frame: base_link           # frame of ~/markers and of ~/goal_point (the arm's base_link, DH frame 0)
    markers_period: 0.1             # s between ~/markers (0 = off)
