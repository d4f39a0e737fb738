# Grey-box model of the twin rotor's pitch axis (yaw locked), written as a transfer function of
# physical parameters: the main rotor's speed follows its voltage with the lag Tm, its thrust
# (gain kt, N m/V at the pitch axis) turns the beam (inertia I) against gravity's restoring
# moment (kg, N m/rad about the balance point) and the bearing damping c:
#
#   I theta'' + c theta' + kg theta = kt w,    Tm w' + w = u
#
#   theta / u = kt / I / ((Tm s + 1) (s^2 + c/I s + kg/I))
#
# From the pitch angle alone only kt/I, c/I, kg/I and Tm are identifiable: the inertia I comes
# from the CAD model and is fixed. True values (the acquire plant below): I = 0.07 kg m^2,
# kg = 0.14 N m/rad (0.225 Hz), c = 0.02 N m s/rad (zeta 0.1), kt = 0.05 N m/V, Tm = 1 s.
#
#   sysdiag acquire -c configs/trms-pitch-greybox.yaml -o runs/trms/pitch.h5
#   sysdiag identify runs/trms/pitch.h5 -c configs/trms-pitch-greybox.yaml -o runs/trms/pitch_gb.json
schema_version: 1

system:
  name: trms-pitch-greybox
  ts: 0.05
  inputs:
    - {name: main_rotor, unit: V, quantity: voltage}
  outputs:
    - {name: pitch, unit: rad, quantity: angle}

acquire:
  source: simulate
  duration: 200
  seed: 31
  excitation:
    type: prbs
    bandwidth: 1.0
    amplitude: 0.5
  plant:
    type: tf
    num: [0.7142857142857143]
    den: [1.0, 1.2857142857142858, 2.2857142857142856, 2.0]
  noise:
    snr_db: 30

identify:
  structure: greybox
  model:
    parameters:
      - {name: I, unit: kg m^2, value: 0.07, fixed: true}
      - {name: kg, unit: N m/rad, value: 0.1, min: 0.0}
      - {name: c, unit: N m s/rad, value: 0.03, min: 0.0}
      - {name: kt, unit: N m/V, value: 0.04, min: 0.0}
      - {name: Tm, unit: s, value: 0.7, min: 0.0}
    num: ["kt / (I * Tm)"]
    den: ["1", "c/I + 1/Tm", "kg/I + c/(I*Tm)", "kg / (I*Tm)"]
