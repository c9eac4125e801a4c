"""ROS-free loops that join the simulator and the controllers: the tier-2 closed loop, collect's loops, the solver
benchmark, the control benchmark. Above mpc/, model/ and sim/; below the nodes and the CLI."""
