# Seed section 5: hold the end effector at f(q0) = (1.366, 2.366) against gravity for 5 s.
# Without null-space damping (-p damping:=false) the arm keeps moving in its self-motion.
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
    path: hold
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
