# fishuav shared defaults, ROS 2 parameter-file form: serves every node in every namespace.
# Values from the thesis (Tables 5.1, 5.2) and SPEC §5; SI units noted per key.
# Scenario files (forage.yaml, evade.yaml, chase.yaml) override only what differs.
/**:
  ros__parameters:
    vehicle:
      mass: 0.5                 # kg (Table 5.1)
      arm_length: 0.2           # m, lever L (Table 5.1)
      inertia_x: 4.85e-3        # kg m^2 (Table 5.1)
      inertia_y: 4.85e-3        # kg m^2
      inertia_z: 8.81e-3        # kg m^2
      rotor_inertia: 3.36e-5    # kg m^2, I_R (Table 5.1)
      thrust_factor: 2.92e-6    # N s^2 (b, Table 5.1)
      drag_factor: 1.12e-7      # N m s^2 (d, Table 5.1)
      gravity: 9.81             # m/s^2
      rotor_speed_min: 0.0      # rad/s (SPEC §2.4)
      rotor_speed_max: 1000.0   # rad/s (SPEC §2.4)
      tilt_max: 0.5235987755982988  # rad, theta_max = 30 deg (SPEC §2.1)
      velocity_gain: [5.0, 5.0, 5.0]  # 1/s, k1 k2 k3 (§5.1)
      pid_kp: 0.5               # attitude PID, N m / rad (§5.1)
      pid_ki: 0.1               # N m / (rad s)
      pid_kd: 0.3               # N m s / rad
      vertical_accel_limit: 4.905  # m/s^2, |u~3| <= 0.5 g (SPEC §2.1)
      azimuth_deadband: 0.05    # m/s^2, below it psi_d is held (SPEC §2.2)
      mode: reduced             # reduced (thesis 3.13, roll = 0) | full (exact rigid body, SPEC §1 Mode B) | thesis_full (printed 3.12)
      controller: thesis        # thesis (SPEC §2) | thesis_pi (+ velocity integral) | geometric (SO(3), full only) (SPEC §8.5)
      velocity_integral_gain: [1.0, 1.0, 1.0]  # 1/s^2, K_i of thesis_pi and geometric (NED axes)
      attitude_bandwidth: 14.0  # rad/s, omega_n of the geometric attitude loop (k_R = omega_n^2 J)
      attitude_damping: 0.7     # 1, zeta of the geometric attitude loop (k_Omega = 2 zeta omega_n J)
      linear_drag: 0.0          # N s/m, k_D: drag -k_D (v - wind) (SPEC §8.4; 0 = thesis, no drag)
      motor_time_constant: 0.0  # s, tau_m of first-order motors (SPEC §8.4; 0 = instant rotors)
      integrator_step: 0.001    # s, RK4 step h, controllers every h (SPEC §1)
    swarm:
      n: 27                     # number of UAVs (Table 5.2)
      dt: 0.2                   # s, network step / command hold (Table 5.2)
      ideal_distance: 6.0       # m, r (Table 5.2)
      comm_range: 9.0           # m, R = 1.5 r (SPEC §3.5; thesis's 4 m cannot be literal)
      sensing_range: 30.0       # m, R_s (SPEC §3.5)
      max_neighbors: 3          # N_k^max (Table 5.2)
      step_size: 0.5            # mu, ATC step for w^f, w^p (Table 5.2)
      global_velocity_step: 0.5 # mu_v (SPEC §3.3)
      combination_rule: metropolis  # metropolis | uniform | relative_degree (SPEC §3.4)
      alpha: 1.0                # weight of v^a (Table 5.2)
      beta: 2.0                 # weight of v^b (Table 5.2)
      gamma: 2.0                # weight of delta, 1/s (Table 5.2)
      lambda_: 0.5              # lambda (Table 5.2)
      v_max: 2.0                # m/s (SPEC §5)
      arrival_radius: 5.0       # m, r_arr (SPEC §4.1)
      attacker_radius: 10.0     # m, r_p (Table 5.2)
      sigma_direction: 0.05     # 1, sigma_u (SPEC §3.1)
      sigma_range: 0.5          # m, sigma_d (SPEC §3.1)
      separation_guard: true    # SPEC §4.5b
      separation_radius: 4.0    # m, r_safe
      separation_gain: 1.5      # 1/s, k_sep
      separation_horizon: 1.0   # s, tau
      lattice_jitter: 0.3       # m, std of the initial jitter (SPEC §5)
      resilient_combine: false  # gate neighbours' psi^f/psi^p before combining (fault tolerance, README)
      resilience_gate: 3.0      # 1, gate in measurement spreads sigma_s
      liar: -1                  # agent broadcasting false estimates (-1: none)
      liar_offset: [40.0, -40.0, 0.0]  # m, added to the liar's broadcast psi^f and psi^p
      drop_rate: 0.0            # 1, probability that one ATC exchange l -> k is lost per step (radio model)
      target_estimator: position  # position (thesis) | constant_velocity (alpha-beta diffusion filter, SPEC §8.1)
      target_velocity_gain: 0.05  # 1, kappa of constant_velocity (stable: 4 - 2 mu - kappa > 0)
      target_feedforward: true  # constant_velocity: pursuit adds u^f / alpha in Zone I
    attacker:
      enabled: true
      start: [5.0, 5.0, 5.0]    # m, world ENU (Table 5.2)
      speed_ratio: 0.8          # c, attacker speed = c v_max (SPEC §4.6)
      step_size: 0.5            # nu (SPEC §4.6)
      capture_radius: 1.0       # m, r_cap (SPEC §4.6)
      capture_by_segment: false # also test closest approach of the step's two segments (SPEC §4.6)
      tactic: nearest           # nearest (thesis) | split (greedy assignment) | intercept (aim ahead), SPEC §8.3
      prediction_horizon: 5.0   # s, intercept: the longest look-ahead of the aim point
      velocity_gain: 0.05       # 1, intercept: kappa of the alpha-beta track of the chased UAV
    # attackers:                # SPEC §8.3, K >= 1 named entries over the attacker: block's values, e.g.
    #   names: [west, south]    # attacker j = the j-th name: /attacker/odom, /attacker_1/odom, ...
    #   west: {start: [-15.0, 6.0, 6.0], tactic: split}
    #   south: {start: [6.0, -15.0, 6.0], speed_ratio: 1.0}
    world:
      body_radius: 0.3          # m, r_b against obstacles (SPEC §8.2)
      obstacle_range: 10.0      # m, R_o: obstacles within this clearance are sensed
      obstacle_influence: 4.0   # m, d_o: repulsion below this predicted clearance
      obstacle_gain: 1.5        # 1/s, k_o
      obstacle_horizon: 1.0     # s, tau_o: predicted position x + tau_o v
      obstacle_standoff: 1.0    # m, c_min: the clearance the avoidance keeps (velocity floor)
      obstacle_margin: 1.0      # m, starts and target must clear obstacles by r_b + this
      occlusion: false          # line of sight: links, proximity and measurements through obstacles are lost
      obstacles:                # SPEC §8.2; named entries (parameter files hold no lists of maps), e.g.
        names: []               #   names: [pillar_a]  and  pillar_a: {shape: cylinder, center: [20, 25],
                                #   radius: 1.5, z_min: -100, z_max: 100}; sphere: center [x, y, z], radius;
                                #   box: min [x, y, z], max [x, y, z]  (config/forest.yaml has a stand)
      wind:                     # SPEC §8.4; all zero = still air (thesis). Acts through vehicle.linear_drag
        mean: [0.0, 0.0, 0.0]   # m/s, mean wind, world ENU
        gust_std: 0.0           # m/s, sigma of the fleet-wide Gauss-Markov gusts, each axis
        gust_time_constant: 2.0 # s, correlation time T of the gusts
        turbulence_std: 0.0     # m/s, sigma of each vehicle's own turbulence (0 = none)
        turbulence_time_constant: 0.5  # s, its correlation time
    mission:
      scenario: evade           # the scenario file config/<scenario>.yaml
      end_test: evade           # forage (centroid within r_arr, all within 1.5 r_p) | evade (centroid within 1.5 r_p)
      target: [50.0, 50.0, 50.0]  # m, food w^f (Table 5.2)
      max_time: 300.0           # s, T_max (SPEC §5)
      seed: 7                   # default seed of every run
      target_motion:            # SPEC §8.1; static = the thesis (mission.target stays put)
        kind: static            # static | linear | circle | figure8 | waypoints | random_walk
        velocity: [1.0, 0.0, 0.0]  # m/s, ENU (linear)
        radius: 20.0            # m (circle, centred on mission.target)
        speed: 1.0              # m/s (circle, waypoints)
        vertical_amplitude: 0.0 # m (circle: z = c_z + A sin(w t))
        amplitude: 20.0         # m (figure8)
        angular_rate: 0.04      # rad/s (figure8)
        waypoints: [70.0, 50.0, 50.0, 70.0, 70.0, 50.0, 50.0, 70.0, 50.0]  # m, flat x1 y1 z1 x2 ... (waypoints)
        loop: true              # waypoints: repeat the path
        sigma: 0.5              # m/s, velocity std (random_walk, Ornstein-Uhlenbeck)
        time_constant: 10.0     # s (random_walk)
        speed_max: 1.5          # m/s, speed cap (random_walk)
