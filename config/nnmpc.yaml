# nnmpc_node parameters (reach_nnmpc/nodes/nnmpc_node.py) and THE source of the NNMPC's tuned defaults: MPCConfig()
# reads the controller's keys from this file (reach_nnmpc/mpc/config_file.py; the package ships it as
# reach_nnmpc/data/nnmpc.yaml). How the values were chosen: docs/tuning.md. An empty list = the built-in value.
/**/nnmpc_node:
  ros__parameters:
    model_path: ""                  # "" = the packaged reach_nnmpc/data/default_model.npz
    joints: [axis_e, axis_d, axis_c, axis_b]
    horizon: 7
    dt: 0.05                        # s; must equal the model's dt
    q1: [929.5, 370.2, 304.6, 303.4]  # position error weight [1/rad²]
    q2: [14.12, 21.76, 7.822, 12.0] # velocity error weight [s²/rad²]
    r: [0.6, 1.0, 1.563, 23.03]     # command change weight [1/(N·m)²]
    p: [307.9, 263.0, 1333.8, 60.0] # the paper's integral-of-error weight [1/(rad·s)²]
    integral_limit: 0.5             # rad·s, |∫e dt| clamp (the paper's integral's anti-windup)
    u_min: [-6.0, -6.0, -6.0, -0.55]  # N·m, inside the driver's current clamp (±9.07 / ±1.42 N·m)
    u_max: [6.0, 6.0, 6.0, 0.55]
    solver: cobyla                  # cobyla (NLopt LN_COBYLA) | slsqp (exact gradients) | sqp (Gauss-Newton SQP) | sqp (Gauss-Newton SQP)
    max_evals: 110
    max_solve_ms: 18.0              # wall-time cut-off per solve
    rhobeg: 1.5                     # COBYLA initial step, in the cobyla_scaling variables
    cobyla_scaling: hessian         # COBYLA variables: hessian (Gauss-Newton curvature) | box (v = u/u_max)
    xtol: 0.001
    blocks: [1, 2, 4]               # move blocking (sum = horizon)
    disturbance_estimate: true      # offset-free: input-disturbance Kalman filter (mpc/disturbance.py)
    disturbance_process_std: [2.0, 2.0, 2.0, 0.2]     # N·m/√s, random-walk rate of d (bandwidth)
    disturbance_noise_q: [0.002, 0.002, 0.002, 0.002]  # rad, one-step residual σ (position)
    disturbance_noise_dq: [0.05, 0.05, 0.05, 0.05]     # rad/s, one-step residual σ (velocity)
    disturbance_noise_per_speed: [0.0, 0.0, 0.0, 0.0]  # (rad/s)/(rad/s), σ_dq growth with the joint's speed
    disturbance_noise_per_torque: [0.0, 0.0, 0.0, 0.0] # (rad/s)/(N·m), σ_dq growth with a command step
    disturbance_initial_std: [3.0, 3.0, 3.0, 0.5]      # N·m, prior σ of d (and the cap of its variance)
    disturbance_limit: [6.0, 6.0, 6.0, 1.0]            # N·m, |d̂| clamp
    disturbance_gain_process_std: [0.0, 0.0, 0.0, 0.0] # 1/√s, random walk of the input gain g (0 = not estimated)
    disturbance_gain_initial_std: [0.0, 0.0, 0.0, 0.0] # prior σ of g
    disturbance_integral_gain: [0.0, 0.0, 0.0, 0.0]    # N·m/(rad·s), integral push of d̂ by the position error
    disturbance_integral_speed: 0.05                   # rad/s, v0 of the push's stillness weight 1/(1+(q̇/v0)²)
    model_correction: 0.0           # optional velocity-bias correction, 0 = off (not in the paper)
    torque_integral_gain: [0.0, 0.0, 0.0, 0.0]  # N·m/(rad·s): optional torque-offset integrator (0 = off)
    torque_integral_limit: [2.0, 2.0, 2.0, 0.4]   # N·m
    torque_integral_deadband: 0.005 # rad
    torque_integral_speed: 0.05     # rad/s
    delay_steps: 1                  # command delay compensated [periods]: 1 = driver command_sync: cycle (default),
                                    # 0 = command_sync: immediate
    delay_fraction: 0.0             # with delay_steps 0: lag of the same-cycle command [periods] (bench_latency.py)
    delay_fraction: 0.0             # with delay_steps 0: lag of the same-cycle command [periods] (bench_latency.py)
    controller: nnmpc               # nnmpc | pid (the baseline, mpc/pid.py; no model needed)
    adaptation: false               # on-line weight adaptation (reach_nnmpc/mpc/adaptation.py)
    state_timeout: 0.25             # s; older / later states are not commanded on (driver then holds position)
    reference: []                   # initial reference [rad]; empty = hold the first measured position
    diagnostics_period: 1.0
