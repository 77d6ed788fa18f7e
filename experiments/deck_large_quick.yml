# The large-deck grid of deck_large.yml at the reduced budget of the small-deck tables: 120k
# training frames a cell (an N = 16 cell is ~25-30 min on one core of this 2-core machine; N = 32
# and 64 cost about 2x and 4x that). Run it in parts; --resume skips the cells already done:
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
