# Defaults of GradElastic/Push-v0. Every key is a keyword of gymnasium.make;
# lengths in world units (the arena spans [-arena_half_size, arena_half_size]^2),
# times in seconds. Plain data: nothing here is evaluated.
shape: ball              # a primitive (ball, box, ring, lshape, star) or a .png/.npy path
size: 16                 # voxels across the primitive
body_diameter: 0.4       # world size of the voxel grid's longest side
stiffness: 4.0           # material value E (energy per unit area per strain^2)
density: 1.0             # mass per unit area
damping: 2.0             # rate [1/s] of the damping of non-rigid motion
volume_stiffness: 0.0    # stiffness of each element's volume energy, relative to its shape stiffness, >= 0 (0: off)
table_friction: 1.0      # Coulomb deceleration of the table, mu * g [length/s^2]
control_dt: 0.05         # seconds per env step
max_substeps: 10000      # most sub-steps per env step (a stiffer or faster scene refuses)
manipulator_radius: 0.06
manipulator_speed: 0.5   # largest speed of the circle [length/s]
manipulator_friction: 0.3
grade: 0                 # fine band beside the surface, in units
max_level: null          # cap on coarsening (0: one element per voxel)
element_budget: null     # or an element count: the most accurate mesh that fits
arena_half_size: 1.0
goal_tolerance: 0.1      # success radius around the goal
render_width: 256
render_height: 256
