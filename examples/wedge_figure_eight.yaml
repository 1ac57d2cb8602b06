# Four followers in a wedge behind a leader on a figure-eight; at 60 s the wedge opens into a line
# abreast, the references moving smoothly over 8 s.   snpd reproduce --config examples/wedge_figure_eight.yaml
duration: 120
path: {kind: figure_eight, size: 0.8, period: 120}
formation: {shape: wedge, followers: 4, spacing: 0.3}
formation_switches:
  - {time: 60, blend: 8, shape: line_abreast, spacing: 0.5}
