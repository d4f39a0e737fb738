# Grey-box identification of the nozzle's gimbal axis: the physical model written on paper,
# its five parameters estimated from a simulated record (sysdiag identify --structure greybox).
#
# A torque motor (gain Km, first-order lag tau) turns the gimbal and nozzle (inertia J) against
# the torsional stiffness k of the flexure pivot and its damping c:
#
#   theta'' = (T - c theta' - k theta) / J,    T' = (Km u - T) / tau
#
# states x = [theta, theta', T]; the nozzle angle and the motor torque (current sensor) are
# measured. True values (the acquire plant below): J = 0.02 kg m^2, k = 4 N m/rad (2.25 Hz),
# c = 0.1 N m s/rad (zeta 0.18), Km = 1.5 N m/V, tau = 0.02 s. Both outputs are needed: from
# the angle alone only Km/J, k/J, c/J and tau are identifiable.
#
#   sysdiag acquire -c configs/nozzle-gimbal-greybox.yaml -o runs/gimbal/data.h5
#   sysdiag identify runs/gimbal/data.h5 -c configs/nozzle-gimbal-greybox.yaml -o runs/gimbal/model.json
schema_version: 1

system:
  name: nozzle-gimbal-axis
  ts: 0.005
  inputs:
    - {name: command, unit: V, quantity: voltage}
  outputs:
    - {name: nozzle, unit: rad, quantity: angle}
    - {name: torque, unit: N m, quantity: torque}

acquire:
  source: simulate
  duration: 20
  seed: 21
  excitation:
    type: prbs
    bandwidth: 20.0
    amplitude: 1.0
  plant:
    type: ss
    A: [[0.0, 1.0, 0.0], [-200.0, -5.0, 50.0], [0.0, 0.0, -50.0]]
    B: [[0.0], [0.0], [75.0]]
    C: [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
  noise:
    snr_db: 30

identify:
  structure: greybox
  hold: zoh
  model:
    states: [theta, omega, torque]
    parameters:
      - {name: J, unit: kg m^2, value: 0.03, min: 0.0}
      - {name: k, unit: N m/rad, value: 3.0, min: 0.0}
      - {name: c, unit: N m s/rad, value: 0.2, min: 0.0}
      - {name: Km, unit: N m/V, value: 1.0, min: 0.0}
      - {name: tau, unit: s, value: 0.03, min: 0.0}
    A:
      - [0, 1, 0]
      - [-k/J, -c/J, 1/J]
      - [0, 0, -1/tau]
    B:
      - [0]
      - [0]
      - [Km/tau]
    C:
      - [1, 0, 0]
      - [0, 0, 1]
