# Defaults of GradElastic/Push3D-v0. Every key is a keyword of gymnasium.make;
# lengths in world units (the arena spans [-arena_half_size, arena_half_size]^2 of
# the table, z up from the table at z = 0), times in seconds. Plain data.
shape: ball              # a primitive (ball, box, ...) or a .npy volume path
size: 8                  # voxels across the primitive
body_diameter: 0.4       # world size of the voxel grid's longest side
stiffness: 10.0          # material value E (energy per unit volume per strain^2)
density: 1.0             # mass per unit volume
damping: 4.0             # rate [1/s] of the damping of non-rigid motion
volume_stiffness: 0.0    # stiffness of each element's volume energy, relative to its shape stiffness (0: off)
gravity: 1.0             # its magnitude [length/s^2], down -z (0: none)
floor_friction: 0.5      # Coulomb mu of the table
drag: 1.0                # linear drag rate [1/s] on every vertex: air and rolling resistance
control_dt: 0.05         # seconds per env step
max_substeps: 10000      # most sub-steps per env step (a stiffer or faster scene refuses)
manipulator_radius: 0.06 # the vertical cylinder
manipulator_speed: 0.5   # its largest speed [length/s]
manipulator_friction: 0.3
grade: 0                 # fine band beside the surface, in units
max_level: null          # cap on coarsening (0: one element per voxel)
element_budget: null     # or an element count: the most accurate mesh that fits
arena_half_size: 1.0
surface_points: 64       # surface vertices in the observation (null: all), farthest-point sampled
goal_tolerance: 0.1      # success radius around the goal, seen from above
camera: null             # null (the default view), a preset name or {eye, target, fov}
render_width: 256
render_height: 256
