# nnmpc_node parameters (reach_nnmpc/nodes/nnmpc_node.py) and THE source of the NNMPC's tuned defaults: MPCConfig()
# reads the controller's keys from this file (reach_nnmpc/mpc/config_file.py; the package ships it as
# reach_nnmpc/data/nnmpc.yaml). How the values were chosen (training seeds of the control benchmark):
# docs/tuning.md. An empty list = the built-in value.
/**/nnmpc_node:
  ros__parameters:
    model_path: ""                  # "" = the packaged model of `mount` (reach_nnmpc/data/default_model[_inverted].npz)
    mount: upright                  # upright | inverted (base roll π): the packaged model and the PID's feed-forward
    joints: [axis_e, axis_d, axis_c, axis_b]
    horizon: 7                      # periods of 0.05 s (0.35 s): the paper's horizon (16 measured: docs/tuning.md)
    dt: 0.05                        # s; must equal the model's dt
    blocks: [1, 2, 4]               # move blocking (sum = horizon): u_0 free, then blocks of equal commands
    q1: [2938.5, 672.0, 1006.5, 1248.0]  # position error weight [1/rad²]
    q2: [12.5, 9.04, 12.3, 17.0]    # velocity error weight [s²/rad²]
    r: [1.9, 0.143, 0.962, 1.39]   # command change weight [1/(N·m)²]
    p: [0.0, 0.0, 0.0, 0.0]         # the paper's integral-of-error weight [1/(rad·s)²] (0: offsets go to the estimator)
    integral_limit: 0.5             # rad·s, |∫e dt| clamp (the paper's integral's only anti-windup)
    u_min: [-8.5, -8.5, -8.5, -1.3] # N·m, 94 % / 92 % of the driver's current clamp (±9.07 / ±1.42 N·m)
    u_max: [8.5, 8.5, 8.5, 1.3]
    solver: sqp                     # sqp (Gauss-Newton SQP) | cobyla (NLopt LN_COBYLA) | slsqp (exact gradients)
    sqp_maxiter: 6                  # Gauss-Newton SQP iterations per solve (warm-started)
    sqp_restart_iters: 3            # SQP iterations of a second run from zero torque (0 = none)
    max_evals: 160                  # COBYLA's evaluation budget
    max_solve_ms: 18.0              # wall-time cut-off per solve
    rhobeg: 0.7                     # COBYLA initial step, in the cobyla_scaling variables
    cobyla_scaling: hessian         # COBYLA variables: hessian (Gauss-Newton curvature) | box (v = u/u_max)
    xtol: 0.001
    disturbance_estimate: true      # offset-free: input-disturbance Kalman filter (mpc/disturbance.py)
    disturbance_process_std: [0.43586, 0.43586, 0.43586, 0.043586]   # N·m/√s, random walk of d (the filter's bandwidth)
    disturbance_noise_q: [0.003, 0.003, 0.004, 0.008]         # rad, one-step residual σ at rest (position)
    disturbance_noise_dq: [0.0319, 0.0319, 0.0446, 0.0955]    # rad/s, one-step residual σ at rest (velocity)
    disturbance_noise_per_speed: [0.0628, 0.0628, 0.0628, 0.251]  # (rad/s)/(rad/s): σ grows with the speed
    disturbance_noise_per_torque: [0.0574, 0.0574, 0.0717, 0.359] # (rad/s)/(N·m): σ grows with a command step
    disturbance_initial_std: [1.0, 1.0, 1.0, 0.2]             # N·m, prior σ of d (and the cap of its variance)
    disturbance_limit: [6.0, 6.0, 6.0, 1.0]                   # N·m, |d̂| clamp
    disturbance_gain_process_std: [0.35696, 0.35696, 0.35696, 0.35696] # 1/√s, random walk of the input gain g
    disturbance_gain_initial_std: [0.5, 0.5, 0.5, 0.5]        # prior σ of g (0 and 0 above: g not estimated)
    disturbance_gain_max: 10.0                                # ĝ ≤ this (floor 0.3): a light wrist answers up to ~5× the model
    disturbance_damping_process_std: [0.2, 0.2, 0.1, 0.05]     # N·m·s/rad/√s, random walk of the damping β the model lacks
    disturbance_damping_initial_std: [1.0, 1.0, 0.5, 0.2]     # N·m·s/rad, prior σ of β (input g·u + d − β·q̇)
    disturbance_damping_limit: [3.0, 3.0, 1.5, 0.5]           # |β̂| ≤ this; all 0 = β not estimated (round 5: docs/tuning.md)
    disturbance_integral_gain: [218.8, 460.0, 136.0, 138.0]    # N·m/(rad·s), integral push of d̂ at rest
    disturbance_integral_speed: 0.073                          # rad/s, v0 of the push's stillness 1/(1+(q̇/v0)²)
    reference_shaping: true         # a step of the position reference → accelerate, cruise, exponential approach
    shaping_speed: [0.7084, 0.7084, 0.7084, 0.8096]  # rad/s, cruise: 96 % (B 100 %) of the nominal no-load speed at 15 V
    shaping_accel: [2.2, 2.2, 2.2, 3.3]        # rad/s², acceleration from rest
    shaping_rate: [2.8, 2.2625, 2.4875, 3.1]   # 1/s, exponential rate of the approach (speed = rate · distance left)
    model_correction: 0.0           # optional velocity-bias correction, 0 = off (not in the paper)
    torque_integral_gain: [0.0, 0.0, 0.0, 0.0]  # N·m/(rad·s): optional torque-offset integrator (0 = off)
    torque_integral_limit: [2.0, 2.0, 2.0, 0.4]   # N·m
    torque_integral_deadband: 0.005 # rad
    torque_integral_speed: 0.05     # rad/s
    delay_steps: 0                  # command delay compensated [periods]: 0 = driver command_sync: immediate
                                    # (default), 1 = command_sync: cycle (then delay_fraction 0)
    delay_fraction: 0.5             # with delay_steps 0: lag of the same-cycle command [periods] (bench_latency.py)
    controller: nnmpc               # nnmpc | pid (the baseline, mpc/pid.py, gains in reach_nnmpc/data/pid.yaml)
    adaptation: false               # on-line weight adaptation (reach_nnmpc/mpc/adaptation.py)
    state_timeout: 0.25             # s; older / later states are not commanded on (driver then holds position)
    reference: []                   # initial reference [rad]; empty = hold the first measured position
    diagnostics_period: 1.0
    base_frame: base_link           # frame of ~/markers and of ~/goal_point (the arm's base_link, DH frame 0)
    markers_period: 0.1             # s between ~/markers (0 = off)
