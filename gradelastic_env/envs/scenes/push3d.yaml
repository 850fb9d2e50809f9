# Defaults of GradElastic/Push3D-v0. Every key is a keyword of gymnasium.make;
# SI units: lengths in metres (the arena spans [-arena_half_size, arena_half_size]^2
# of the table, z up from the table at z = 0), times in seconds, the material in Pa
# and kg/m^3. Plain data.
shape: ball              # a primitive (ball, box, ...) or a .npy volume path
size: 8                  # voxels across the primitive
body_diameter: 0.4       # the voxel grid's longest side [m]
# the material: a soft gel (as Push-v0's, a little firmer to stand under gravity);
# poisson_ratio 0 keeps the volume energy off and the env fast (see the README)
young_modulus: 3500.0    # [Pa]
poisson_ratio: 0.0
density: 1050.0          # [kg/m^3]
stiffness: null          # expert: the model's own shape stiffness [Pa] instead of the two above
volume_stiffness: null   # expert: the model's own volume-energy stiffness (>= 0, relative)
damping: 4.0             # rate [1/s] of the damping of non-rigid motion
gravity: 1.0             # its magnitude [m/s^2], down -z (0: none)
floor_friction: 0.5      # Coulomb mu of the table
drag: 1.0                # linear drag rate [1/s] on every vertex: air and rolling resistance
control_dt: 0.05         # seconds per env step
max_substeps: 10000      # most sub-steps per env step (a stiffer or faster scene refuses)
manipulator_radius: 0.06 # the vertical cylinder [m]
manipulator_speed: 0.5   # its largest speed [m/s]
manipulator_friction: 0.3
grade: 0                 # fine band beside the surface, in units
max_level: null          # cap on coarsening (0: one element per voxel)
element_budget: null     # or an element count: the most accurate mesh that fits
arena_half_size: 1.0
randomize: {}            # ranges drawn at every reset, e.g. {young_modulus: [2000, 5000], floor_friction: [0.3, 0.8]}
surface_points: 64       # surface vertices in the observation (null: all), farthest-point sampled
goal_tolerance: 0.1      # success radius around the goal, seen from above
camera: null             # null (the default view), a preset name or {eye, target, fov}
render_width: 256
render_height: 256
