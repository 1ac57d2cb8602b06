# The four-robot wedge with every frame rendered, detected and localized: the camera hangs 3.6 m
# up so that the whole figure-eight with its wedge (3.1 m x 2.4 m) stays in view; the 0.10 m tags
# then span about 18 px, so the detector runs without decimation.
#   snpd reproduce --config examples/wedge_rendered.yaml
duration: 120
camera_kind: render
path: {kind: figure_eight, size: 0.8, period: 120}
formation: {shape: wedge, followers: 4, spacing: 0.3}
render: {center: [0.05, 0.3], camera_height: 3.6, detector: {quad_decimate: 1.0}, frame_loss: 0.01}
