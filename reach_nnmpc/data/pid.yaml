# The PID baseline (reach_nnmpc/mpc/pid.py), as the nnmpc_node (controller: pid) and the control benchmark run it.
# Written by bench/tune_pid.py on the benchmark's training seeds; reported on validation seeds (docs/benchmarks.md).
# kp [N·m/rad], ki [N·m/(rad·s)], kd [N·m·s/rad] per joint E, D, C, B; anti_windup: clamp | back_calculation;
# tracking_time [s] (back-calculation only); gravity_feedforward: add the unloaded nominal arm's static torque.
kp: [29.43748500482586, 56.71851489869804, 36.8214368560131, 9.74132934145727]
ki: [51.28248201409239, 27.329741445290335, 24.80242348998307, 5.2771838330748855]
kd: [3.9358463761717117, 2.514866490864082, 1.8253447329441488, 0.4384361373482684]
anti_windup: clamp
tracking_time: 0.10442087327017625
gravity_feedforward: true
tuning: 'bench/tune_pid.py --seed 1 --cases 80 --candidates 60 --search-seed 2 --sigma 0.25 0.08: score -0.215'
