# Seed section 4.3: one turn of the circle of centre (1.5, 1) and radius 0.5 in T = 5 s,
# starting at (2, 1) = f(q0) with q0 = (0, 0, pi/2).
/**:
  ros__parameters:
    robot.link_lengths: [1.0, 1.0, 1.0]
    robot.link_masses: [10.0, 10.0, 10.0]
    robot.com_fractions: [0.5, 0.5, 0.5]
    gravity: true
    g: 9.81
    q0: [0.0, 0.0, 1.5707963267948966]
    dt: 0.001
    duration: 5.0
    settle: 0.0
    mode: lockstep
redres_traj:
  ros__parameters:
    path: circular
    circular.center: [1.5, 1.0]
    circular.radius: 0.5
    circular.turns: 1.0
    circular.phase: 0.0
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
