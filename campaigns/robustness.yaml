# Robustness of the default pick-and-place pipeline to arm changes, objects and seeds.
#
#   softarm campaign campaigns/robustness.yaml --out runs/campaign-robustness
#   softarm report runs/campaign-robustness
#
# The verdict per arm variant (study "relearn"): the whole pipeline (identification, design,
# phases, warm start, joint learning, 30 trials) run on the changed arm, as a user with that arm
# would run it. A pipeline costs 3-4 minutes of wall time alone on this 2-core machine and about
# 13 minutes on a worker when other sessions load it to 12-17, so it runs once per variant
# (seed index 1, a seed the sources did not use): 7 runs, the five arm changes the learning
# issue names first. The nominal arm's pipeline verdict is study "source". Five seeds each
# (35 runs) would take two to four hours here.
#
# Objects of unknown mass (issue #13): the object's mass is the twin's (truth,
# twin.scene.object_mass_kg) and the stack is told only the prior range
# (pick_and_place.object_mass_prior_kg: [0.05, 0.35] kg) and estimates it online, as in
# benchmarks/unknown_mass.py and docs/mass_estimation.md. Study "source-range" is that
# benchmark's range run: the pipeline on the default arm with each trial's object drawn from
# 0.05-0.35 kg. Study "learnt-object" runs its learnt state (model, correction, mass calibration)
# on fixed objects of 0.05, 0.125, 0.275 and 0.35 kg, 1 seed; "relearn-object" learns the
# joint cycle again from it on each fixed object (no identification, no phases alone).
#
# Sensitivity (study "learnt"): the model and correction learnt once on the default arm with the
# default 0.2 kg object known (study "source") used without relearning on each changed arm,
# 1 seed x 30 trials: how far the learnt cycle carries. Not the verdict of a variant. (One
# seed, not five, so that the campaign fits the session that ran it on a machine loaded 12-17;
# the spec's `seeds: 5` keeps the seed indices of the earlier campaign; relearn runs the
# variants the learning issue names first.)
#
# Seed index k is the k-th child of SeedSequence(seed) in every study and variant, so variants
# are compared on the same disturbance draws. Estimated wall time on 2 workers: about 45 minutes
# on a quiet machine, 90-100 minutes at a load of 12-17.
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
  # a slower motion capture: 100 Hz frames available 10 ms after capture (default 200 Hz, 5 ms)
  mocap100hz-10ms:
    twin.mocap.rate_hz: 100
    twin.mocap.latency_ms: 10.0
  # a softer link: first flexible mode at 14 Hz (default 20 Hz)
  flex14hz:
    twin.joint.flex_freq_hz: 14.0
  # objects of unknown mass: each trial's object drawn from 0.05-0.35 kg, the stack told the range
  object-range:
    twin.scene.object_mass_range_kg: [0.05, 0.35]
    pick_and_place.object_mass_prior_kg: [0.05, 0.35]
  # fixed objects of 0.05-0.35 kg (default 0.2 kg), the stack told only the range
  mass0.05:
    twin.scene.object_mass_kg: 0.05
    pick_and_place.object_mass_prior_kg: [0.05, 0.35]
  mass0.125:
    twin.scene.object_mass_kg: 0.125
    pick_and_place.object_mass_prior_kg: [0.05, 0.35]
  mass0.275:
    twin.scene.object_mass_kg: 0.275
    pick_and_place.object_mass_prior_kg: [0.05, 0.35]
  mass0.35:
    twin.scene.object_mass_kg: 0.35
    pick_and_place.object_mass_prior_kg: [0.05, 0.35]
studies:
  - name: source
    kind: pipeline
    variants: [nominal]
    seeds: [0]
    trials: 30
  - name: source-range
    kind: pipeline
    variants: [object-range]
    seeds: [0]
    trials: 30
  - name: relearn
    kind: pipeline
    variants: [gain-30, stiffness-30, valve-30, gain+30, stiffness+30, mocap100hz-10ms,
               flex14hz]
    seeds: [1]
    trials: 30
  - name: learnt
    kind: trials
    from_cell: source/nominal/seed0
    variants: [nominal, stiffness-30, stiffness+30, gain-30, gain+30, valve-30,
               mocap100hz-10ms, flex14hz]
    seeds: [0]
    trials: 30
  - name: learnt-object
    kind: trials
    from_cell: source-range/object-range/seed0
    variants: [mass0.05, mass0.125, mass0.275, mass0.35]
    seeds: [0]
    trials: 30
  - name: relearn-object
    kind: learn
    from_cell: source-range/object-range/seed0
    variants: [mass0.05, mass0.125, mass0.275, mass0.35]
    seeds: [1]
    trials: 30
    set: [pick_and_place.iteration0_trials=0]
