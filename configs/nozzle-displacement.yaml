# Displacement variant of configs/nozzle.yaml. The servo-driven thruster nozzle of the ICCMS 2012 paper, modelled as a single-degree-of-freedom
# spring-mass-damper (m = 2 kg, k = 6000 N/m, c = 5 N s/m: fn = 8.72 Hz, zeta = 0.0228) driven by a
# random force and measured by a displacement sensor. 500 Hz sampling, 20 s records,
# white measurement noise at 30 dB SNR; the output is the displacement of the mass.
schema_version: 1

system:
  name: nozzle
  ts: 0.002
  inputs:
    - {name: force, unit: N, quantity: force}
  outputs:
    - {name: disp, unit: m, quantity: displacement}

acquire:
  source: simulate
  duration: 20
  seed: 1
  excitation:
    type: gaussian          # white random force up to Nyquist, std 10 N
    amplitude: 10
  plant:
    type: sdof
    m: 2.0
    k: 6000.0
    c: 5.0
    output: displacement
  noise:
    snr_db: 30
  experiments:
    estimation:
      description: healthy record for identification
      seed: 1
    validation:
      description: healthy record, new input and noise, for validation
      seed: 2
    servo_pulse:
      description: the paper's trapezoidal servo pulse (rise, hold, fall)
      duration: 2
      excitation: {type: trapezoid, amplitude: 10, start: 0.1, rise: 0.05, hold: 0.3, fall: 0.05}
    stiffness_fault:
      description: a record with the stiffness 1 % low from the start
      seed: 3
      faults:
        - {kind: stiffness, change: -0.01, at: 0}
    stiffness_fault_online:
      description: stiffness -2 % switched on at t = 10 s of a 30 s record
      seed: 4
      duration: 30
      faults:
        - {kind: stiffness, change: -0.02, at: 10}
    sensor_bias:
      description: sensor bias of 5 % of the output RMS
      seed: 5
      faults:
        - {kind: sensor_bias, value_rms_fraction: 0.05}

identify:
  # Output-error model: the ZOH image of 1 / (m s^2 + c s + k) is exactly OE(nb=2, nf=2, nk=1).
  structure: oe
  nb: 2
  nf: 2
  nk: 1
