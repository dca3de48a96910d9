# Seed section 4.2: linear path from f(q0), q0 = (pi/6, pi/6, pi/6), to (2.5, 0) in T = 5 s.
# Default scenario: gravity on, null-space damping on, k = 2.
# Variants: -p gravity:=false  -p damping:=false  -p k:=0
/**:
  ros__parameters:
    robot.link_lengths: [1.0, 1.0, 1.0]
    robot.link_masses: [10.0, 10.0, 10.0]
    robot.com_fractions: [0.5, 0.5, 0.5]
    gravity: true
    g: 9.81
    q0: [0.5235987755982988, 0.5235987755982988, 0.5235987755982988]
    dt: 0.001
    duration: 5.0
    settle: 0.0
    mode: lockstep
redres_traj:
  ros__parameters:
    path: linear
    linear.end: [2.5, 0.0]
redres_controller:
  ros__parameters:
    k: 2.0
    kp: [400.0, 400.0]
    kd: [40.0, 40.0]
    kd_null: [40.0, 40.0, 40.0]
    damping: true
    pinv: robust
redres_sim:
  ros__parameters:
    integrator: rk4
