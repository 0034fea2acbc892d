# The 60° return within the issue-16 line (max α ≤ 1.5°, β ≤ 1.0° after learning):
# p̄ raised through the swing and held to its end (rise_hold; by 0.5 bar on the nominal twin,
# the raise chosen on the arm), and each trial's actuation gain normalised from its pre-roll
# hold. The model must cover p̄ up to 1.5 bar, so the identification range is widened; the
# pick's approach keeps the paper's 1.2 bar; the feedback keeps 45° over the (p̄, m) grid.
# docs/constrained_ilc.md, the last sections.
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
  # the return's coefficient is chosen on the arm (stage return_path): the return is learnt
  # alone with each candidate and the lowest median over the repeats of max(e_α/1.5°, e_β/1.0°)
  # is kept, unless a larger raise's repeats are not significantly worse (a one-sided
  # Mann-Whitney test at pick_and_place.return_choice_significance): 0.5 bar on the nominal
  # twin; 0.3 bar on the twin with 30 % less actuation gain or 30 % more stiffness;
  # `softarm learn --task return` uses stiffness_path_bar's 0.5 bar
  return_bar_candidates: [0.0, 0.3, 0.5]
control:
  trial_gain_max_rel: 0.1
  # the model identified over the wider range has a larger η at p̄ = 1.0 bar (where the carry and
  # the ejection run), so the same 55° rule gives a slower true loop there; 45° over the grid
  # gives the ejection back its accuracy (docs/constrained_ilc.md)
  grid_phase_margin_deg: 45
