# Robustness of the default pick-and-place pipeline to arm changes, objects and seeds.
#
#   softarm campaign campaigns/robustness.yaml --out runs/campaign-robustness
#   softarm report runs/campaign-robustness
#
# Question 1 (study "learnt"): does the cycle learnt once on the default arm survive a changed
# arm? Every variant x 5 seeds runs 30 trials with the model and the learnt correction of the
# default run (study "source"), on the changed twin, without relearning. A trial costs about
# 0.3 s here, so these 12 x 5 x 30 = 1,800 trials take a few minutes on 2 workers.
#
# Question 2 (studies "relearn" and "relearn-object"): does the pipeline (identification,
# design, learning) work on the changed arm, and learning from the default run's state on a
# changed object? A pipeline run costs 2-3 minutes of wall time here (about 65 s of
# CPU), so it runs for the arm changes once (seed index 1, a seed the source did not use), not
# for every seed: 8 runs instead of 60. The object masses are not relearnt: the stack is told
# the object's mass (pick_and_place.object_mass_kg, scheduling and feedforward) and the learnt
# correction is resampled onto that object's cycle.
#
# Seed index k is the k-th child of SeedSequence(seed) in every study and variant, so variants
# are compared on the same disturbance draws. Estimated wall time on this 2-core machine,
# shared: 20-30 minutes.
name: robustness
seed: 14
seeds: 5
variants:
  nominal: {}
  # the joint's stiffness k = k_m + kappa p_mean, both terms scaled (Prony branches follow)
  stiffness-30:
    twin.joint.stiffness_base_nm_rad: {scale: 0.7}
    twin.joint.stiffness_per_bar_nm_rad: {scale: 0.7}
  stiffness+30:
    twin.joint.stiffness_base_nm_rad: {scale: 1.3}
    twin.joint.stiffness_per_bar_nm_rad: {scale: 1.3}
  # the bellows' actuation gain eta (torque per bar)
  gain-30:
    twin.actuation.eta_nm_per_bar: {scale: 0.7}
  gain+30:
    twin.actuation.eta_nm_per_bar: {scale: 1.3}
  # the valves' sonic conductance, supply and exhaust
  valve-30:
    twin.pneumatics.sonic_conductance_dm3_s_bar: {scale: 0.7}
  # objects from 0.05 to 0.35 kg (default 0.2 kg), their mass known to the stack
  mass0.05:
    pick_and_place.object_mass_kg: 0.05
  mass0.125:
    pick_and_place.object_mass_kg: 0.125
  mass0.275:
    pick_and_place.object_mass_kg: 0.275
  mass0.35:
    pick_and_place.object_mass_kg: 0.35
  # a slower motion capture: 100 Hz frames available 10 ms after capture (default 200 Hz, 5 ms)
  mocap100hz-10ms:
    twin.mocap.rate_hz: 100
    twin.mocap.latency_ms: 10.0
  # a softer link: first flexible mode at 14 Hz (default 20 Hz)
  flex14hz:
    twin.joint.flex_freq_hz: 14.0
studies:
  - name: source
    kind: pipeline
    variants: [nominal]
    seeds: [0]
    trials: 30
  - name: learnt
    kind: trials
    from_cell: source/nominal/seed0
    variants: all
    trials: 30
  - name: relearn
    kind: pipeline
    variants: [nominal, stiffness-30, stiffness+30, gain-30, gain+30, valve-30,
               mocap100hz-10ms, flex14hz]
    seeds: [1]
    trials: 30
  # an object of another mass changes the cycle the stack plans (scheduling, feedforward): the
  # learnt correction resampled onto it is a start, not a solution (study "learnt"), so these
  # cells learn the joint cycle again from it (no identification, no phases: about 1 minute)
  - name: relearn-object
    kind: learn
    from_cell: source/nominal/seed0
    variants: [mass0.05, mass0.125, mass0.275, mass0.35]
    seeds: [1]
    trials: 30
    set: [pick_and_place.iteration0_trials=0]
