# The seed paper's "weights": a set of weights packed together, 1 kg, 3 × 3 inches wide and long, 2 inches high
# (the seed paper's "Controller evaluation"). Material chosen: steel (§5.2 also gives lead and aluminium).
# Numbers and their sources: docs/physics.md §5.2/§5.3 ("§" below). Offsets and inertia in the TCP frame
# (z out of the jaws along the forearm, x across the jaws).
name: weights
description: >-
  1 kg of steel weights packed in a 3 × 3 × 2 inch (76.2 × 76.2 × 50.8 mm) bundle, gripped on its axis with the
  COM 0.03 m past the TCP. Steel displaces 0.127 L (the bundle's envelope is 0.295 L, the rest floods), so it
  weighs 0.873 kg in fresh water and loads the shoulder D most (§5.3: 1.48 N·m at r1).
mass: 1.0                       # kg, given (seed paper)
volume: 1.27e-4                 # m³, steel 1 kg / 7870 kg/m³ = 0.127 L -> 0.873 kg net (§5.2)
com_offset: [0.0, 0.0, 0.03]    # m, §5.2 range 0.02–0.05 m; 0.03 m reproduces the §5.3 "1 kg steel block" row
# box of the bundle's envelope: m(b² + c²)/12 with a = b = 0.0762 m (x, y), c = 0.0508 m (z)
inertia: [6.99e-4, 6.99e-4, 9.68e-4, 0.0, 0.0, 0.0]  # kg·m² about the COM: xx, yy, zz, xy, xz, yz
drag_coefficient: 1.05          # flat face (§5.2)
drag_area: 5.81e-3              # m², the 3 × 3 inch face
added_mass: 0.295               # kg, Ca = 1 (as §3.2) × ρ × the 0.295 L envelope
