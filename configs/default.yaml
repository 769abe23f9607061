# The bundled demo (`make demo`, `fare-patrol demo`): the recycling-yard map, a peer on a
# loopback TCP port, state and logs under out/. Every field is described in docs/config.md.
robot_id: demo
map: maps/recycling_yard.yaml        # relative to this file
sensor:
  fov_deg: 90.0                      # camera field of view [deg]
  range_m: 5.0                       # camera range [m]
robot:
  radius_m: 0.15
  v_lin_mps: 0.3
  v_ang_radps: 0.52
planner:
  strategy: lattice
  coverage_target: 0.95
  seed: 0
  heading_step_deg: 15.0
  time_budget_s: 2.0
zenoh:
  mode: peer
  listen: [tcp/127.0.0.1:7447]
revisit:
  deadline_factor: 1.5               # overdue when unseen for 1.5 x the planned loop time
  check_interval_s: 1.0
failure:
  goal_timeout_factor: 3.0
  goal_timeout_slack_s: 10.0
  retries: 2
  skip: true
bridge:
  lost_after_s: 5.0
logging:
  mcap_dir: ../out/logs
  rotate_mb: 256
  rotate_s: 3600
  flush_interval_s: 1.0
state_dir: ../out/state
remote_commands:
  enabled: false
