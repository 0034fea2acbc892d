# The 60° return within the issue-16 line (max α ≤ 1.5°, β ≤ 1.0° after learning):
# p̄ raised by 0.5 bar through the swing and held to its end (rise_hold), and each trial's
# actuation gain normalised from its pre-roll hold. The model must cover p̄ up to 1.5 bar, so
# the identification range is widened; the pick's approach keeps the paper's 1.2 bar; the
# feedback keeps 45° over the (p̄, m) grid.
# docs/constrained_ilc.md, the last sections. `softarm learn --task return` uses
# stiffness_path_bar as given (the candidates are the pipeline's).
#
#   softarm pick-and-place --config examples/return_stiffness.yaml --trials 50 --out runs/ret
#   softarm identify --config examples/return_stiffness.yaml --out runs/wide
#   softarm learn --task return --config examples/return_stiffness.yaml \
#       --model runs/wide/model.json --set learning.constraints=true --out runs/ret_alone
arm:
  pbar_range_bar: [1.0, 1.6]
pick_and_place:
  approach_pbar_bar: 1.2
  stiffness_path_bar: [0.0, 0.0, 0.5]
  return_stiffness_shape: rise_hold
  # return_bar_candidates: [0.2, 0.3, 0.5] would choose the coefficient on the arm (stage
  # return_path); its score from one learning per candidate is noisy (on the nominal twin at
  # seed 2 it chose 0.3 bar and the return got worse), so the example keeps 0.5 bar fixed
control:
  trial_gain_max_rel: 0.1
  # the model identified over the wider range has a larger η at p̄ = 1.0 bar (where the carry and
  # the ejection run), so the same 55° rule gives a slower true loop there; 45° over the grid
  # gives the ejection back its accuracy (docs/constrained_ilc.md)
  grid_phase_margin_deg: 45
