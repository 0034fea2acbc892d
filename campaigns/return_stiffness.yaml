# The arm variants of campaigns/robustness.yaml (study "relearn"), re-run with the return's
# accuracy settings of examples/return_stiffness.yaml: the whole pipeline on each changed arm,
# 30 trials, seed index 1 (the same disturbance draws as the robustness campaign's relearn).
#
#   softarm campaign campaigns/return_stiffness.yaml --out runs/campaign-return --workers 2
#   python benchmarks/warm_start_vs_joint.py runs/campaign-return/cells/relearn --trials 30
name: return-stiffness
seed: 14
seeds: 5
config: ../examples/return_stiffness.yaml
variants:
  nominal: {}
  stiffness-30:
    twin.joint.stiffness_base_nm_rad: {scale: 0.7}
    twin.joint.stiffness_per_bar_nm_rad: {scale: 0.7}
  stiffness+30:
    twin.joint.stiffness_base_nm_rad: {scale: 1.3}
    twin.joint.stiffness_per_bar_nm_rad: {scale: 1.3}
  gain-30:
    twin.actuation.eta_nm_per_bar: {scale: 0.7}
  gain+30:
    twin.actuation.eta_nm_per_bar: {scale: 1.3}
  valve-30:
    twin.pneumatics.sonic_conductance_dm3_s_bar: {scale: 0.7}
  mocap100hz-10ms:
    twin.mocap.rate_hz: 100
    twin.mocap.latency_ms: 10.0
  flex14hz:
    twin.joint.flex_freq_hz: 14.0
studies:
  - name: relearn
    kind: pipeline
    variants: [nominal, gain-30, stiffness-30, valve-30, gain+30, stiffness+30, mocap100hz-10ms,
               flex14hz]
    seeds: [1]
    trials: 30
