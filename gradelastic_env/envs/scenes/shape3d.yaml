# Defaults of GradElastic/Shape3D-v0 (see push3d.yaml for the units). The body is
# elasto-plastic: past plastic_yield its rest shape creeps toward its deformed shape.
shape: ball
size: 8
body_diameter: 0.4
# a soft clay paste, firmer than Shape-v0's: it holds its own weight below the yield;
# poisson_ratio 0 keeps the env fast (the plastic creep keeps the volume)
young_modulus: 20000.0   # [Pa]
poisson_ratio: 0.0
density: 1500.0          # [kg/m^3]
stiffness: null
volume_stiffness: null
damping: 4.0
gravity: 1.0
floor_friction: 0.5
drag: 1.0
control_dt: 0.05
max_substeps: 10000
manipulator_radius: 0.1  # the sphere
manipulator_speed: 0.5
manipulator_friction: 0.0   # a smooth press tool
grade: 0
max_level: null
element_budget: null
arena_half_size: 1.0
randomize: {}
surface_points: 64
plastic_yield: 0.08      # strain at which the rest shape starts to creep (above the sag under its weight)
plastic_creep: 20.0      # creep rate [1/s] past the yield
plastic_cap: 0.8         # largest relative change of an element's rest shape
success_threshold: 0.85  # IoU with the target that ends the episode
targets: [flat_0.7, dent_0.3, dent_0.5, squeeze_0.6]
camera: null
render_width: 256
render_height: 256
