# The PID baseline (reach_nnmpc/mpc/pid.py), as the nnmpc_node (controller: pid) and the control benchmark run it.
# Written by bench/tune_pid.py on the benchmark's training seeds; reported on validation seeds (docs/benchmarks.md).
# kp [N·m/rad], ki [N·m/(rad·s)], kd [N·m·s/rad] per joint E, D, C, B; anti_windup: clamp | back_calculation;
# tracking_time [s] (back-calculation only); gravity_feedforward: add the unloaded nominal arm's static torque.
kp: [28.860576844875805, 52.291147451201425, 21.896663235941567, 5.621293634212352]
ki: [66.12662767577874, 23.08670479307825, 28.997863137359374, 7.6958223205341385]
kd: [3.721558157301062, 2.4335881491303506, 2.47243719145659, 0.33627087980321285]
anti_windup: clamp
tracking_time: 0.08122219157449462  # unused with clamp
gravity_feedforward: true
tuning: "bench/tune_pid.py --seed 1 --cases 80 --candidates 60 --search-seed 1 --sigma 0.25 0.08 --start bench/results/tune_pid.json: score -0.280"
