duration: 200.0
seed: 0
controller:
  reference: [-0.6, 0.0]
  d: 0.1
  neuron_x:
    R: 0.001
    eta: 0.1
    lam: 0.001
    P0:
    - [1.0, 0.0]
    - [0.0, 1.0]
    Q:
    - [0.01, 0.0]
    - [0.0, 0.01]
    w0: [0.0, 0.0]
  neuron_y:
    R: 0.001
    eta: 0.1
    lam: 0.001
    P0:
    - [1.0, 0.0]
    - [0.0, 1.0]
    Q:
    - [0.01, 0.0]
    - [0.0, 0.01]
    w0: [0.0, 0.0]
  limits: {v_max: 0.2, w_max: 0.9}
  leader_velocity: commanded
  velocity_filter_tau: 0.2
robot: {wheel_radius: 0.033, wheel_separation: 0.287, v_max: 0.26, w_max: 1.82, command_resolution: 0.01,
  wheel_time_constant: 0.1, substeps: 1}
camera: {rate: 30.0, latency_frames: 3, noise_xy: 0.0007, noise_theta: 0.003, drop_probability: 0.01}
camera_kind: model
path: {kind: circle, radius: 0.6, speed: 0.1}
follower_initial: [-0.9, 0.2, 0.0]
metrics: {converged_error: 0.02, failure_error: 0.1, saturation_window: 5.0, saturation_share: 0.5,
  last_window: 10.0}
render:
  center: [0.0, 0.75]
  camera_height: 3.0
  detector: {quad_decimate: 1.5}
  frame_loss: 0.01
disturbances: []
formation: null
formation_switches: []
initial_offset: [-0.2, 0.2]
