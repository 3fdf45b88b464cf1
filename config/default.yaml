# monospheres reference configuration: every option, its unit and the paper's default.
# A user config names only what it changes; unknown keys are refused at start-up.

mapping:
  gamma: 2.0  # stable-point threshold on VioFrame.quality (position std. or observation distance) [m]
  max_points_per_frame: 2000  # larger frames are cut to this many points
  max_new_point_distance: 20.0  # farther tracked points are not inserted as obstacles [m]
  held_hidden_margin: 0.5  # a held point this far (or 10 % of the depth, if more) behind the measured points' depth mesh is hidden [m]
  depth_shrink: 0.03  # P_f ends this fraction of its depth short of the depth mesh (monocular depth error grows with depth)
  xi: 0.3  # obstacle point resolution (DBOF replacement radius) [m]
  alpha: 1.1  # DBOF: delete a point in P_f only if closer than alpha*d_m
  dbof_enabled: true  # distance-based obstacle filtering (off: delete every point in P_f)
  new_spheres_per_update: 150  # candidate spheres sampled inside P_f
  max_sample_distance: 20.0  # candidates at most this far along a ray [m]
  r_min: 1.6  # smallest sphere radius kept [m]
  r_max: 10.0  # largest sphere radius [m]
  vehicle_radius: 0.8  # candidates need more clearance than this [m]
  redundancy_factor: 0.9  # a sphere is redundant next to a neighbour closer than f*(r_i+r_j)/2
  frontier_resolution: 1.5  # minimal spacing between frontiers [m]
  frontier_samples_per_update: 100  # points sampled on P_f's surface
  frontier_band_min: 0.3  # frontier kept from this x r_min off the spheres
  frontier_band_max: 1.7  # ... up to this x r_min off the nearest sphere surface
  frontier_obstacle_clearance: 1.5  # frontiers closer than this to an obstacle point are deleted [m]
  frontier_max_obstacle_distance: 10.0  # frontiers farther than this from every obstacle are deleted [m]
  ovde:  # open-area virtual depth
    enabled: true  # add virtual depth points in open areas
    grid_cols: 6  # virtual points per image row
    grid_rows: 6  # virtual points per image column
    image_fraction: 0.6  # central fraction of the image the grid spans
    distance: 15.0  # distance of virtual points from the camera [m]
    pose_buffer: 10  # earlier poses kept for the visibility and parallax test
    min_poses_visible: 2  # earlier poses that must also see the virtual point
    new_pose_distance: 0.3  # translation that adds a buffer pose [m]
    new_pose_angle: 0.785398  # rotation that adds a buffer pose [rad]
    min_parallax: 0.07  # minimal parallax between two poses [rad]
    min_elevation: -1.5708  # no virtual points on rays below this elevation (-pi/2: off, as in the paper) [rad]
    obstacle_cone_angle: 0.15  # a tracked point within this angle of the ray vetoes the virtual point [rad]
    depth_cap_distance: 1.5  # a virtual point is no farther along its ray than the nearest known point this close to the ray [m]
    bearing_noise: 1.0  # feature bearing noise for the parallax needed to reach depth std gamma [px]

exploration:
  viewpoint_samples: 300  # viewpoints sampled per planning iteration
  min_frontiers_per_viewpoint: 7  # frontiers a viewpoint must see
  frontier_visibility_distance: 10.0  # frontier seen up to this range [m]
  viewpoint_fov: 2.094395  # horizontal field of view in which a viewpoint sees frontiers [rad]
  viewpoint_vertical_fov: 1.570796  # vertical field of view in which a viewpoint sees frontiers [rad]
  cost_discount: 0.05  # lambda in the NBV score frontiers*exp(-lambda*path_cost) [1/m]
  blocking_distance: 7.0  # no viewpoint this close to a visited one [m]
  blocking_heading: 1.047198  # ... with a heading difference below this [rad]
  blocking_enabled: true  # viewpoint blocking (VPB)
  local_radius: 15.0  # local exploration radius tried first [m]
  path_margin: 0.0  # path shortcuts keep this much more than the vehicle radius from sphere surfaces [m]
  max_path_slope: 0.785398  # steeper path segments are folded into zigzags (pi/2: off); below the camera's vertical half FoV [rad]
  min_planning_radius: 1.6  # spheres smaller than this are not used [m]
  clearance_weight: 50.0  # w in the edge cost d*(1 + w*s^2)
  clearance_radius: 4.0  # s = max(0, 1 - r/clearance_radius): spheres this large are not penalised [m]
  viewpoint_margin: 1.0  # viewpoints keep this much more than the vehicle radius from their sphere's surface (as far as the sphere allows) [m]
  min_viewpoint_distance: 3.0  # viewpoints closer than this to the vehicle are not sampled [m]
  reaching_distance: 1.0  # a viewpoint counts as reached within this [m]
  replan_rate: 5.0  # planning iterations per second [Hz]
  cycle:  # goal keeping and start-up moves
    done_confirmations: 5  # consecutive DONE answers before exploration is done
    goal_timeout_base: 20.0  # a goal is dropped after this ... [s]
    goal_timeout_per_metre: 2.0  # ... plus this per metre of path [s/m]
    bootstrap_distance: 2.0  # straight move along the heading while the map is empty [m]
    rejoin_distance: 3.0  # outside free space: fly straight to a usable sphere at most this far [m]

control:
  rate: 50.0  # setpoint rate [Hz]
  max_speed: 2.0  # cruise speed along the path [m/s]
  max_vertical_speed: 1.0  # vertical speed limit [m/s]
  max_acceleration: 2.0  # acceleration limit [m/s^2]
  max_jerk: 4.0  # jerk limit [m/s^3]
  max_yaw_rate: 0.8  # yaw rate limit [rad/s]
  max_yaw_acceleration: 1.6  # yaw acceleration limit [rad/s^2]
  max_yaw_jerk: 8.0  # yaw jerk limit [rad/s^3]
  heading_change_per_metre: 0.314  # at most this heading change per metre travelled [rad/m]
  forward_facing: true  # forward-facing flight (FFF): yaw along the direction of motion
  min_alignment_distance: 1.5  # d_c: the last metres before a viewpoint flown purely translating [m]
  max_heading_offset: 0.6  # FFF: the camera axis stays this close to the direction of motion (half the camera's FoV less the safety tube's angle ahead) [rad]
  heading_lookahead: 1.0  # forward direction = towards the path point this far ahead [m]
  yaw_preview_time: 0.5  # heading is taken this far ahead along the path to cover the yaw lag [s]
  turn_in_place_angle: 1.2  # FFF: with a larger heading error the vehicle stops and turns first [rad]
  carrot_lookahead: 1.5  # carrot distance ahead along the path [m]
  profile_acceleration: 1.0  # deceleration and corner lateral acceleration of the speed profile [m/s^2]
  corner_cut_distance: 0.4  # corner speed as for an arc starting this far before the waypoint [m]
  max_step: 0.1  # a late tick advances the reference by at most this [s]
  reaching_distance: 1.0  # goal reached within this distance [m]
  reached_speed: 0.2  # ... and below this speed [m/s]
  safety_distance: 1.5  # predicted trajectory closer than this to a live point stops the vehicle [m]
  safety_horizon: 3.0  # how far ahead the trajectory is checked [s]
  prediction_step: 0.1  # time step of the predicted trajectory [s]
  geofence_margin: 1.0  # the trajectory must stay this far inside the exploration box [m]

mission:
  takeoff_altitude: 1.5  # take-off height above the start point [m]
  takeoff_tolerance: 0.2  # take-off done this close to the height [m]
  takeoff_timeout: 30.0  # land if take-off takes longer [s]
  preflight_timeout: 30.0  # give up preflight checks after this [s]
  arm_timeout: 10.0  # give up arming after this [s]
  mission_time_limit: 1200.0  # return home this long after take-off [s]
  vio_max_age: 0.5  # a VIO frame older than this is stale [s]
  vio_timeout: 1.0  # hold after VIO is lost or stale this long [s]
  vio_land_timeout: 10.0  # land after VIO is lost this long [s]
  link_timeout: 3.0  # vehicle link lost this long in flight: stop commanding [s]
  mode_switch_grace: 3.0  # the autopilot may be out of the commanded mode this long [s]
  stopped_timeout: 10.0  # hold if no new path arrives this long after a collision stop [s]
  max_worker_restarts: 3  # more worker restarts than this: return home
  battery_capacity_wh: 60.0  # usable battery energy when full [Wh]
  cruise_power_w: 250.0  # power draw in flight [W]
  return_speed: 1.5  # speed assumed for the flight home [m/s]
  descent_speed: 0.7  # speed assumed for the landing [m/s]
  home_detour_factor: 1.5  # no home path known: straight-line distance home times this
  battery_reserve: 0.15  # return when the energy home plus this fraction of capacity is left
  battery_land_floor: 0.1  # land at once below this remaining fraction

sim:
  camera:  # simulated camera
    model: equidistant  # pinhole | equidistant
    width: 752  # image width [px]
    height: 480  # image height [px]
    fx: 227.4  # focal length x [px]
    fy: 227.4  # focal length y [px]
    cx: 376.0  # principal point x [px]
    cy: 240.0  # principal point y [px]
    distortion: [0.0, 0.0, 0.0, 0.0]  # k1..k4 or k1 k2 p1 p2
  frame_rate: 20.0  # VIO point frames per second [Hz]
  world: earthquake  # world name (config/worlds/<name>.yaml) or path to a world file
  seed: 0  # seed of landmarks, noise and disturbances
  dynamics_rate: 50.0  # vehicle dynamics steps per second [Hz]
  sensor:  # sparse monocular VIO model
    max_range: 30.0  # landmarks farther than this are not tracked [m]
    min_range: 0.3  # landmarks closer than this are not tracked [m]
    max_tracked: 250  # tracked landmarks per frame (round-robin over the grid, longest-tracked first)
    feature_grid: 5  # image grid cells per side that share the tracked landmarks
    image_margin: 5.0  # landmarks this close to the border are lost [px]
    min_parallax: 0.05  # ray angle since first seen before a landmark gets a depth [rad]
    pixel_noise: 1.0  # feature noise behind the inverse-depth error [px]
    lateral_noise: 0.5  # position noise across the viewing ray [px]
    max_depth_sigmas: 3.0  # the stable noise samples are clipped to this
    occlusion_tolerance: 0.05  # a ray hit this much short of a landmark occludes it [m]
    landmark_density_scale: 1.0  # multiplies every face's texture density [features/m^2]
    slam_points: 0  # with msckf_period: the longest-tracked landmarks with a depth reported every frame
    msckf_period: 0.0  # other landmarks with a depth are reported once per period (0: every frame) [s]
    point_hold: 0.0  # a reported landmark stays in the frames this long (as vio.openvins.point_hold) [s]
    odometry_rate: 100.0  # odometry messages per second [Hz]
    tracking_loss_rate: 0.0  # expected tracking losses per second (0: never) [1/s]
    tracking_loss_duration: 0.5  # length of one tracking loss [s]
    drift_position: 0.0  # random-walk intensity of the position drift (0: none) [m/sqrt(s)]
    drift_yaw: 0.0  # random-walk intensity of the yaw drift (0: none) [rad/sqrt(s)]
    camera_pitch: 0.0  # downward pitch of the forward camera [rad]
  dynamics:  # vehicle dynamics and position controller
    xy_vel_max: 12.0  # horizontal speed limit (MPC_XY_VEL_MAX) [m/s]
    z_vel_max_up: 3.0  # climb speed limit (MPC_Z_VEL_MAX_UP) [m/s]
    z_vel_max_dn: 1.5  # descent speed limit (MPC_Z_VEL_MAX_DN) [m/s]
    tilt_max: 0.785398  # tilt limit (MPC_TILTMAX_AIR) [rad]
    acc_up_max: 4.0  # upward acceleration limit [m/s^2]
    acc_down_max: 3.0  # downward acceleration limit [m/s^2]
    yaw_rate_max: 0.785398  # yaw rate limit (MPC_YAWRAUTO_MAX) [rad/s]
    xy_p: 0.95  # horizontal position gain (MPC_XY_P) [1/s]
    z_p: 1.0  # vertical position gain (MPC_Z_P) [1/s]
    xy_vel_p: 1.8  # horizontal velocity P (MPC_XY_VEL_P_ACC) [1/s]
    xy_vel_i: 0.4  # horizontal velocity I (MPC_XY_VEL_I_ACC) [1/s^2]
    xy_vel_d: 0.2  # horizontal velocity D (MPC_XY_VEL_D_ACC)
    z_vel_p: 4.0  # vertical velocity P (MPC_Z_VEL_P_ACC) [1/s]
    z_vel_i: 2.0  # vertical velocity I (MPC_Z_VEL_I_ACC) [1/s^2]
    z_vel_d: 0.0  # vertical velocity D (MPC_Z_VEL_D_ACC)
    yaw_p: 2.8  # yaw gain (MC_YAW_P) [1/s]
    attitude_time_constant: 0.1  # lag of the achieved acceleration behind the command [s]
    disturbance_accel: 0.05  # std. of the seeded wind-like acceleration disturbance [m/s^2]
    disturbance_time_constant: 2.0  # correlation time of the disturbance [s]
    max_substep: 0.01  # integration step limit [s]
  battery:  # battery model
    capacity_wh: 77.0  # usable energy (4S 5.2 Ah) [Wh]
    cells: 4  # cells in series
    hover_power_w: 260.0  # electrical power at hover thrust [W]
    base_load_w: 15.0  # avionics and companion computer [W]
    internal_resistance: 0.012  # per-cell internal resistance [ohm]
    initial_remaining: 1.0  # state of charge at start (fraction)
  lockstep:  # closed-loop benchmark rates
    mapping_rate: 5.0  # map updates per second (0: every frame) [Hz]
    planning_rate: 4.0  # planning iterations per second [Hz]
    metrics_period: 1.0  # explored area sampled this often [s]
    volume_period: 10.0  # explored volume sampled this often [s]
    volume_resolution: 1.0  # grid step of the volume estimate [m]

vio:  # VIO adapter process (vio_adapters/)
  openvins:  # OpenVINS topics via zenoh-bridge-ros2dds or a bag
    calibration: ""  # path of kalibr_imucam_chain.yaml (required to start)
    camera: cam0  # camera entry of the calibration file
    key_prefix: ""  # zenoh-bridge-ros2dds namespace prepended to the topic keys
    odometry_topic: ov_msckf/odomimu  # nav_msgs/Odometry of the IMU in the global frame
    cloud_topics: [ov_msckf/points_slam, ov_msckf/points_msckf]  # sensor_msgs/PointCloud2 topics merged per stamp
    world_frame: global  # frame id of odometry and clouds (gravity aligned, z up)
    imu_frame: imu  # child frame id of the odometry
    body_imu_rpy: [0.0, 0.0, 0.0]  # IMU orientation in the body FLU frame (roll, pitch, yaw) [rad]
    odometry_history: 2.0  # odometry kept for interpolation [s]
    odometry_wait: 0.3  # a cloud waits this long for odometry after its stamp [s]
    max_odometry_gap: 0.2  # bracketing odometry samples at most this far apart [s]
    stamp_tolerance: 0.002  # an odometry sample this close to a cloud counts as exact [s]
    merge_wait: 0.05  # wait this long for the other cloud topics of a stamp [s]
    lost_timeout: 1.0  # no odometry for this long: tracking LOST [s]
    max_future: 2.0  # stamps this far ahead of the stream are dropped [s]
    max_points: 20000  # clouds with more points are dropped
    association_radius: 0.05  # a point keeps its id if it moved less than this since the last cloud [m]
    origin_epsilon: 1.0e-06  # points this close to the origin are dropped (OpenVINS's spurious point) [m]
    id_field: id  # PointCloud2 field holding landmark ids, used when present
    variance_field: covariance  # PointCloud2 field with the position variance, used when present [m^2]
    point_hold: 0.5  # a point stays in the frames this long after its cloud (MSCKF points come once) [s]
  supervisor:  # child processes the adapter starts and restarts (empty command: not started)
    openvins_command: []  # argv that starts OpenVINS, e.g. [ros2, launch, ov_msckf, subscribe.launch.py]
    bridge_command: []  # argv that starts zenoh-bridge-ros2dds
    restart_delay: 1.0  # first restart back-off [s]
    max_restart_delay: 30.0  # back-off doubles up to this [s]
    stop_timeout: 5.0  # SIGTERM, then SIGKILL after this [s]
  status_period: 1.0  # tracking status published this often [s]
  drop_log_interval: 5.0  # at most one log line per drop reason per this [s]

commands:  # ground-station commands (zenoh queryables monospheres/<vehicle_id>/cmd/<command>)
  enabled: false  # serve commands; off: every command is refused with a reason
  allowed_commands: [start, pause, resume, return_home, land, abort]  # commands served; others are refused
  allowed_peers: []  # zenoh ids (hex) allowed to command; empty: any peer the zenoh link admits
  handler_timeout: 2.0  # longest wait for the daemon's answer [s]

vehicle:  # autopilot link (monospheres_daemon/vehicle/)
  backend: px4  # px4 (MAVSDK) | ardupilot (pymavlink)
  connection_url: udpin://127.0.0.1:14540  # MAVLink connection (MAVSDK URL syntax)
  connect_timeout: 10.0  # wait this long for a heartbeat [s]
  ready_timeout: 30.0  # wait this long for a valid local position [s]
  command_timeout: 10.0  # a command not answered in this time fails [s]
  takeoff_altitude: 2.5  # takeoff height above home [m]
  telemetry_rate: 30.0  # requested rate of position and attitude telemetry [Hz]
  forward_odometry: false  # send the VIO odometry to the autopilot as external vision
  odometry_max_rate: 50.0  # forwarded odometry is thinned to this [Hz]
  ardupilot:  # ArduPilot backend
    set_ekf_origin: false  # send SET_GPS_GLOBAL_ORIGIN at connect (needed without GPS)
    ekf_origin: [47.397742, 8.545594, 488.0]  # EKF origin: latitude, longitude [deg], altitude AMSL [m]
    hold_mode: brake  # the mode hold() and emergency_hold() switch to
    setpoint_resend_rate: 5.0  # the latest setpoint is re-sent at this rate (GUIDED drops it after 3 s) [Hz]
    setpoint_stale: 0.5  # a re-sent setpoint older than this loses its velocity and acceleration [s]

daemon:  # the `monospheres run` process (monospheres_daemon/daemon.py)
  vehicle_id: uav1  # key prefix monospheres/<vehicle_id>/...
  zenoh_config: ""  # zenoh json5 file (empty: a peer on zenoh_listen / zenoh_connect)
  zenoh_listen: [tcp/127.0.0.1:7447]  # zenoh listen endpoints (loopback by default)
  zenoh_connect: []  # zenoh endpoints to connect to
  autostart: false  # start the mission without a ground-station command (SITL)
  bounds_lo: [-50.0, -50.0, -1.0]  # exploration box, low corner (world ENU) [m]
  bounds_hi: [50.0, 50.0, 20.0]  # exploration box, high corner (world ENU) [m]
  bounds_from_sim_world: false  # take the exploration box from sim.world instead (SITL)
  seed: 0  # seed of the map and the viewpoint sampling
  mapping_rate: 10.0  # at most this many map updates per second (newest frame, when the worker is idle) [Hz]
  home_plan_period: 1.0  # the path home is re-planned this often (battery estimate, return) [s]
  checkpoint_period: 10.0  # the map worker saves the map this often [s]
  worker_hang_timeout: 1.0  # a request unanswered this long: hung [s]
  worker_startup_timeout: 30.0  # a worker not ready after this: down [s]
  worker_restart_delay: 0.5  # wait this long before a restart [s]
  command_retry_interval: 1.0  # arm / take-off / land / offboard start retried this often [s]
  watchdog_stall: 0.3  # control loop silent this long while streaming: emergency hold [s]
  shutdown_action: hold  # on SIGTERM in flight: autopilot hold or land
  shutdown_timeout: 5.0  # longest wait per shutdown step [s]
  telemetry:  # telemetry rates
    state_rate: 5.0  # mission and vehicle state [Hz]
    pose_rate: 15.0  # vehicle pose and velocity [Hz]
    map_rate: 1.0  # map snapshots [Hz]
    map_max_obstacle_points: 5000  # map telemetry carries at most this many obstacle points (decimated)
