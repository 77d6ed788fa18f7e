# The large-deck grid of deck_large.yml at the reduced budget of the small-deck tables: 120k
# training frames a cell (measured on one core of a 2-core machine: ~25-33 min an N = 16 cell,
# ~55-68 min an N = 32 cell, ~2 h an N = 64 cell). Run it in parts; --resume skips the cells done:
#   embodied sweep --conf-file experiments/deck_large_quick.yml --max-concurrent 1 --resume \
#       --only N=16 --only D_target=unconstrained,2 --only seed=0
#   embodied report results/deck_large_quick
# Everything not set here comes from deck_large.yml (extends).
name: deck_large_quick
extends: deck_large.yml
description: >-
  EDPF-BDR on the large deck (48 x 24, four aircraft, four supply points), N in {16, 32, 64},
  D_target in {unconstrained, 0, 1, 2, 3}, no disturbance, at a reduced budget of 120k training
  frames a cell (the budget of the small-deck tables). Not in the paper.
n_timesteps: 120000
