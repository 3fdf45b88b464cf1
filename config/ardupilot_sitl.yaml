# ArduPilot SITL: `monospheres run --config config/ardupilot_sitl.yaml` against the project's SITL vehicle in
# ArduCopter flavour (`monospheres sitl --autopilot ardupilot --world small_room`) and the simulated VIO adapter,
# all on 127.0.0.1. Names only what differs from default.yaml; the rest as config/sim.yaml.
vehicle:
  backend: ardupilot  # pymavlink backend, GUIDED mode
  connection_url: udpin://127.0.0.1:14540  # the SITL vehicle sends to this port
  ardupilot:
    set_ekf_origin: true  # no GPS: the EKF origin comes from the companion
sim:
  world: small_room  # the world the SITL vehicle and the VIO adapter simulate
daemon:
  autostart: true  # no ground station needed
  bounds_from_sim_world: true  # exploration box = the simulated world's bounds
  zenoh_listen: [tcp/127.0.0.1:7447]  # the VIO adapter and the recorder connect here
  zenoh_connect: []
commands:
  enabled: true  # `monospheres cmd uav1 land` etc. work in SITL
