# The thruster nozzle of the ICCMS 2012 paper on its single-axis gimbal, under PID control of
# the nozzle angle. A torque servo (first-order lag, slew-rate limited, saturating) turns the
# gimbal (inertia and bearing friction); the nozzle bends on the gimbal through its flexible
# mode, the paper's spring-mass-damper m = 2 kg, k = 6000 N/m, c = 5 N s/m (fn = 8.72 Hz,
# zeta = 0.0228), which the loop must not excite. 100 Hz digital control.
#
#   sysdiag pid -c configs/nozzle-gimbal.yaml -o runs/nozzle/pid.json --plot runs/nozzle
#
# tunes the loop by the optimiser (minimum IAE, Ms <= 1.6, phase margin >= 45 deg, overshoot
# <= 10 %) and compares it with SIMC, IMC and Ziegler-Nichols on the same plant; the setpoint
# step is also shaped by the ZVD and EI shapers below, designed for the closed loop's
# flexible mode.
schema_version: 1

system:
  name: nozzle-gimbal
  ts: 0.01
  inputs:
    - {name: torque, unit: N m, quantity: torque}
  outputs:
    - {name: nozzle, unit: rad, quantity: angle}

pid:
  ts: 0.01
  plant:
    type: gimbal
    inertia: 0.02        # kg m^2, gimbal and nozzle about the gimbal axis
    friction: 0.2        # N m s/rad, bearing viscous friction (mechanical pole at 10 rad/s)
    servo_gain: 1.0      # N m of torque per N m commanded
    servo_tau: 0.01      # s, the servo's first-order lag
    rate_limit: 2.0      # N m/s, the servo's slew rate
    flex: {m: 2.0, k: 6000.0, c: 5.0}
  method: optimize
  compare: [simc, imc, zn]
  ms_max: 1.6
  min_phase_margin: 45
  max_overshoot: 10
  derivative_filter: 10
  output_limits: [-0.05, 0.05]   # N m, servo torque saturation
  anti_windup: back_calculation
  setpoint: 0.1          # rad (5.7 deg): large enough to saturate the servo
  disturbance: 0.01      # N m load torque step at the servo output
  duration: 8.0
  shaped_setpoint: true

shape:
  shapers:
    - {type: zvd, freq_hz: [8.72]}
    - {type: ei, freq_hz: [8.72], vtol: 0.05}
