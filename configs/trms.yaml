# The twin-rotor MIMO system of the Proc IMechE 2002 paper, pitch axis with the yaw locked:
# main-rotor voltage in, pitch angle out. The plant is the paper's identified fourth-order model
# (eq. 11) at Ts = 0.2 s,
#   y/u = (0.0097 z^3 - 0.0086 z^2 + 0.006 z + 0.0284) / (z^4 - 3.0077 z^3 + 3.5001 z^2 - 1.8096 z + 0.3407),
# with ARMAX noise C = 1 + 0.5 q^-1 at 20 dB SNR. Estimation: a PRBS clocked at the 5 Hz sample
# rate for 60 s (the paper's "5 Hz bandwidth"); validation: a 3211 multistep and a doublet.
schema_version: 1

system:
  name: trms-pitch
  ts: 0.2
  inputs:
    - {name: main_rotor, unit: V, quantity: voltage}
  outputs:
    - {name: pitch, unit: rad, quantity: angle}

acquire:
  source: simulate
  duration: 60
  seed: 11
  excitation:
    type: prbs
    bandwidth: 5.0          # clock at the 5 Hz sample rate: one sample per bit
    amplitude: 0.2
  plant:
    type: polynomial
    ts: 0.2
    A: [1.0, -3.0077, 3.5001, -1.8096, 0.3407]
    B: [0.0097, -0.0086, 0.006, 0.0284]
    C: [1.0, 0.5]
    nk: 1
  noise:
    snr_db: 20
    use_model: true
  experiments:
    estimation:
      description: 60 s PRBS at 5 Hz for identification (300 samples)
      seed: 11
    validation_3211:
      description: 3211 multistep, 1 s clock, for cross-validation
      seed: 12
      duration: 30
      excitation: {type: "3211", clock_period: 1.0, amplitude: 0.2, start: 2.0}
    validation_doublet:
      description: doublet, 2 s half-width, for cross-validation
      seed: 13
      duration: 30
      excitation: {type: doublet, width: 2.0, amplitude: 0.2, start: 2.0}
    actuator_loss:
      description: main-rotor actuator gain 5 % low
      seed: 14
      faults:
        - {kind: actuator_gain, change: -0.05, at: 0}

identify:
  # ARMAX(4,4,1,1) as in the paper (section 5.3), estimated by the prediction-error method.
  structure: armax
  na: 4
  nb: 4
  nc: 1
  nk: 1
