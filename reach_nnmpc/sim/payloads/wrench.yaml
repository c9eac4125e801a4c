# The seed paper's "wrench": 0.5 kg, 12 inches long (the seed paper's "Controller evaluation").
# Numbers and their sources: docs/physics.md §5.2 ("§" below). Offsets and inertia are in the TCP frame:
# z out of the jaws along the forearm, x across the jaws (the wrist link's x), y = z × x.
name: wrench
description: >-
  12-inch (0.305 m) steel wrench gripped near one end, held across the jaws: its COM sits 0.10 m to the side of
  the wrist axis, so gravity loads the wrist rotate B (0.43 N·m at most, §5.3) as well as D and C.
mass: 0.5                       # kg, given (seed paper)
volume: 6.4e-5                  # m³, steel: 0.5 kg / 7850 kg/m³ = 64 cm³ -> 0.436 kg net in fresh water (§5.2)
com_offset: [0.10, 0.0, 0.0]    # m, within the 0–0.15 m of §5.2; across the jaws (§5.2 "across or along")
# rod along x: m·L²/12 = 0.5·0.305²/12 = 3.9e-3 kg·m² transverse (§5.2); about its own axis m·w²/12, w = 0.03 m
inertia: [3.75e-5, 3.9e-3, 3.9e-3, 0.0, 0.0, 0.0]   # kg·m² about the COM: xx, yy, zz, xy, xz, yz (tensor signs)
drag_coefficient: 1.2           # broadside Cd (§5.2)
drag_area: 0.009                # m², 0.30 × 0.03 m broadside (§3.2, §5.2)
added_mass: 0.2                 # kg, broadside ρπ(w/2)²L (§3.2, §5.2)
