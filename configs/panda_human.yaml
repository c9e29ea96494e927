# Default configuration of SafeInvariance/PandaHuman-v1 (the same values as
# PandaHumanV1Env's config; v0 differs only in pushes.magnitude, [10, 40]). Every key is a
# gym.make keyword:
#   gym.make("SafeInvariance/PandaHuman-v1", **yaml.safe_load(open(path)))
# Units: s, m, N, N·m.
frame_skip: 20              # physics steps (1 ms) per policy step -> 50 Hz policy
episode_seconds: 10.0
gravity_compensation: true  # nominal torque = action * tau_max + g(q)
action: torque              # or joint_velocity: action * joint_speed_fraction * qdot_max
                            # or ee_velocity: 3-D end-effector velocity action * ee_speed
joint_speed_fraction: 0.5   # of the joint speed limits, for joint_velocity and ee_velocity
shield_speed_fraction: 0.8  # of the joint speed limits: where the shield's speed rows sit
shield_joint_room: 0.2      # rad: the joint rows keep this far inside their limits as a preference
ee_speed: 0.5               # m/s per axis at |action| = 1, for action: ee_velocity
null_space_gain: 2.0        # 1/s, ee_velocity's pull of the redundant joints to the ready pose
goal_low: [0.3, -0.5, 0.15]
goal_high: [0.7, 0.5, 0.7]
goal_tolerance: 0.05
conflict_probability: 0.3   # episodes whose human first heads between the hand and the goal
initial_joint_noise: 0.1    # rad, around the ready pose
initial_clearance: 0.2      # m, human sphere surfaces from every protected point at reset
protected_points: [link3, link4, link5, link6, link7, hand, ee]
retreat_points: null        # kept inside the human-free cylinder instead of outside the
                            # spheres; null: link3 and link4 where protected, []: none
table_height: 0.0
weight_distance: 1.0
weight_control: 0.1
weight_success: 1.0
weight_progress: 0.0        # s/m: reward += weight_progress * (speed at which |p - goal| fell)
weight_precision: 0.0       # reward += weight_precision * (1 - tanh(|p - goal| / goal_tolerance))
human:
  radii: [0.4]              # the paper's hand sphere c_r = 0.4 m
  offsets:
  - [0.0, 0.0, 0.0]
  peak_speed: 1.0           # m/s, below the ISO/TS 15066 hand speed of 1.6 m/s
  min_speed_fraction: 0.5
  pause: [0.0, 1.0]
  workspace_low: [-0.9, -0.9, 0.0]
  workspace_high: [1.3, 0.9, 1.2]
  keep_out_radius: 0.25     # free cylinder around the base axis the robot can retreat into
pushes:
  rate: 0.3                 # pushes per second (Poisson)
  magnitude: [2.0, 5.5]     # N, peak: within the certified push budget (docs/guarantee.md, P4)
  duration: [0.2, 1.0]      # s
  bodies: [hand]
  measured: true            # expose the push as measured external torque (F/T sensor)
human_csv: null             # a CSV of time, x, y, z replaces the random human
plant_perturbation:         # the simulated plant per episode vs the shield's nominal model (P1')
  mass: 0.0                 # relative: every rigid body's mass within (1 +- mass)
  inertia: 0.0              # relative: its rotational inertia within (1 +- inertia)
  motor_constant: 0.0       # relative: each motor's torque constant within (1 +- this)
  coulomb: 0.0              # N.m: largest Coulomb friction per joint
  viscous: 0.0              # N.m.s/rad: largest viscous friction per joint
actuation_delay: 0          # physics steps the motors apply a torque late (a shield refuses > 0)
state_error:                # what the observation makes of the joint state (the shield reads it exact)
  position: 0.0             # rad: observed q rounded to a multiple of this (an encoder's quantum)
  velocity: 0.0             # rad/s: observed qdot + U(-velocity, velocity)
