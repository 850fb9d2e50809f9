# Defaults of GradElastic/Shape-v0 (see push.yaml for the units). The body is
# elasto-plastic: past plastic_yield its rest shape creeps toward its deformed shape.
shape: ball
size: 16
body_diameter: 0.4
# a soft clay paste: a press squeezes the whole body (at a fifth of it the circle cuts
# through); poisson_ratio 0 keeps the env fast (the plastic creep keeps the area)
young_modulus: 15000.0   # [Pa]
poisson_ratio: 0.0
density: 1500.0          # [kg/m^3] (per metre of thickness)
stiffness: null
volume_stiffness: null
damping: 4.0
table_friction: 1.0
control_dt: 0.05
max_substeps: 10000      # most sub-steps per env step (a stiffer or faster scene refuses)
manipulator_radius: 0.12  # a broad pusher (0.6 x the body radius) spreads the press
manipulator_speed: 0.5
manipulator_friction: 0.3
grade: 0
max_level: null
element_budget: null
arena_half_size: 1.0
randomize: {}
plastic_yield: 0.01      # strain at which the rest shape starts to creep (low: the squeeze stays)
plastic_creep: 20.0      # creep rate [1/s] past the yield
plastic_cap: 0.8         # largest relative change of an element's rest shape
success_threshold: 0.88  # IoU with the target that ends the episode (every target starts <= 0.82)
# The target family, one drawn uniformly at every reset (see envs/shape.py): two
# depths of each kind, two-sided (an ellipse, a squeeze: pressed from opposite
# sides in turn) and one-sided (a flattened side, a dent).
targets: [ellipse_1.4, ellipse_1.5, squeeze_0.65, squeeze_0.7, flat_0.4, flat_0.5, dent_0.7, dent_0.9]
render_width: 256
render_height: 256
