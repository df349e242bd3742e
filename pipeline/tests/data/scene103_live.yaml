image: scene103_live.pgm
mode: trinary
resolution: 0.05
origin: [-3.4000000000000004, -2.0500000000000003, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
