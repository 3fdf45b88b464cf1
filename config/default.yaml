# monospheres reference configuration: every option, its unit and the paper's default.
# A user config names only what it changes; unknown keys are refused at start-up.

mapping:
  gamma: 2.0  # stable-point threshold on VioFrame.quality (position std. or observation distance) [m]
  max_points_per_frame: 2000  # larger frames are cut to this many points
  max_new_point_distance: 20.0  # farther tracked points are not inserted as obstacles [m]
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
    obstacle_cone_angle: 0.15  # a tracked point within this angle of the ray vetoes the virtual point [rad]

exploration:
  viewpoint_samples: 300  # viewpoints sampled per planning iteration
  min_frontiers_per_viewpoint: 7  # frontiers a viewpoint must see
  frontier_visibility_distance: 10.0  # frontier seen up to this range [m]
  blocking_distance: 7.0  # no viewpoint this close to a visited one [m]
  blocking_heading: 1.047198  # ... with a heading difference below this [rad]
  blocking_enabled: true  # viewpoint blocking (VPB)
  local_radius: 15.0  # local exploration radius tried first [m]
  min_planning_radius: 1.6  # spheres smaller than this are not used [m]
  clearance_weight: 50.0  # w in the edge cost d*(1 + w*s^2)
  reaching_distance: 1.0  # a viewpoint counts as reached within this [m]
  replan_rate: 5.0  # planning iterations per second [Hz]

control:
  rate: 50.0  # setpoint rate [Hz]
  max_speed: 2.0  # cruise speed along the path [m/s]
  max_vertical_speed: 1.0  # vertical speed limit [m/s]
  max_acceleration: 2.0  # acceleration limit [m/s^2]
  max_jerk: 4.0  # jerk limit [m/s^3]
  max_yaw_rate: 0.8  # yaw rate limit [rad/s]
  heading_change_per_metre: 0.314  # at most this heading change per metre travelled [rad/m]
  forward_facing: true  # forward-facing flight (FFF): yaw along the direction of motion
  safety_distance: 1.0  # predicted trajectory closer than this to a live point stops the vehicle [m]
  safety_horizon: 3.0  # how far ahead the trajectory is checked [s]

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
