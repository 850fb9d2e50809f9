# Defaults of GradElastic/Push-v0. Every key is a keyword of gymnasium.make;
# SI units: lengths in metres (the arena spans [-arena_half_size, arena_half_size]^2),
# times in seconds, the material in Pa and kg/m^3. The 2D body is a slab in plane
# strain, per metre of thickness. Plain data: nothing here is evaluated.
shape: ball              # a primitive (ball, box, ring, lshape, star) or a .png/.npy path
size: 16                 # voxels across the primitive
body_diameter: 0.4       # the voxel grid's longest side [m]
# the material: a soft gel (gelatin-like). poisson_ratio in [0, 0.49]; 0 keeps the volume
# energy off and the env fast (0.45, a gel's, takes 5x the sub-steps: see the README)
young_modulus: 2100.0    # [Pa]
poisson_ratio: 0.0
density: 1050.0          # [kg/m^3] (per metre of thickness)
stiffness: null          # expert: the model's own shape stiffness [Pa] instead of the two above
volume_stiffness: null   # expert: the model's own volume-energy stiffness (>= 0, relative)
damping: 2.0             # rate [1/s] of the damping of non-rigid motion
table_friction: 1.0      # Coulomb deceleration of the table, mu * g [m/s^2]
control_dt: 0.05         # seconds per env step
max_substeps: 10000      # most sub-steps per env step (a stiffer or faster scene refuses)
manipulator_radius: 0.06 # [m]
manipulator_speed: 0.5   # largest speed of the circle [m/s]
manipulator_friction: 0.3
grade: 0                 # fine band beside the surface, in units
max_level: null          # cap on coarsening (0: one element per voxel)
element_budget: null     # or an element count: the most accurate mesh that fits
arena_half_size: 1.0
randomize: {}            # ranges drawn at every reset, e.g. {young_modulus: [1000, 4000], table_friction: [0.5, 1.5]}
goal_tolerance: 0.1      # success radius around the goal
render_width: 256
render_height: 256
