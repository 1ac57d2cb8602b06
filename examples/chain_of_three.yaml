# Three followers in a chain: each follows the one in front, 0.6 m behind it. summary.json reports
# string_stability: how the error grows along the chain.   snpd reproduce --config examples/chain_of_three.yaml
duration: 120
path: {kind: figure_eight, size: 0.8, period: 120}
formation: {shape: column, followers: 3, spacing: 0.6, chain: true}
