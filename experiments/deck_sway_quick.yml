# Deck sway at the budget of deck_main_quick (120k training frames a cell, 3 seeds): N in {4, 8} x
# {unconstrained, 0, 2, 3}, 24 cells (~6 min a cell at N = 4 on one core). Run it one N at a time;
# --resume skips the cells already done:
#   embodied sweep --conf-file experiments/deck_sway_quick.yml --max-concurrent 1 --resume --only N=4
#   python scripts/deck/reevaluate.py --sweep results/deck_sway_quick --out results/deck_sway_quick_sampled
#   embodied report results/deck_sway_quick
# Everything not set here comes from deck_sway.yml (extends), the same grid at 500k frames a cell.
name: deck_sway_quick
extends: deck_sway.yml
description: >-
  EDPF-BDR under deck sway (disturbance: sway, the deck config's default amplitude and frequency),
  N in {4, 8}, D_target in {unconstrained, 0, 2, 3}; the budget of deck_main_quick (120k frames a cell).
n_timesteps: 120000
