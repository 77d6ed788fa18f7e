# Sudden obstacles, N = 8: {unconstrained, 0, 2} (3 x 3 = 9 cells) at the budget of deck_main_quick
# (120k training frames a cell, 3 seeds).
#   embodied sweep --conf-file experiments/deck_obstacles_quick.yml --max-concurrent 1 --resume
#   python scripts/deck/reevaluate.py --sweep results/deck_obstacles_quick --out results/deck_obstacles_quick_sampled
#   embodied report results/deck_obstacles_quick
# Everything not set here comes from deck_obstacles.yml (extends), the same grid at 500k frames a cell.
name: deck_obstacles_quick
extends: deck_obstacles.yml
description: >-
  EDPF-BDR with sudden obstacles (disturbance: obstacles), N = 8 on the small deck, D_target in
  {unconstrained, 0, 2}: success, reward curve and collisions, at 120k training frames a cell. The paper gives numbers for the
  success rate only ("Low, Unstable" / "Very High" for the rest).
n_timesteps: 120000
