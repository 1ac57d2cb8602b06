# Where does the unregularized SNPD fail? lambda x latency, 10 seeds.   snpd sweep --config examples/sweep_noise_latency.yaml
base: {duration: 120, camera: {noise_xy: 0.0014, noise_theta: 0.006}}
grid:
  controller.neuron.lam: [0, 0.0002, 0.0005, 0.001, 0.005]
  camera.latency_frames: [1, 3, 5]
seeds: 10
