# A real robot: the daemon is a Zenoh client of the robot's router (zenohd or a Python router
# on 127.0.0.1), runs under systemd (systemd/fare-patrol.service) with its state and logs in
# the directories systemd creates for it. The motion bridge publishes fare/r1/bridge/{pose,
# status,clock} at 1x.
robot_id: r1
map: /var/lib/fare-patrol/maps/site.yaml
sensor:
  fov_deg: 70.0
  range_m: 6.0
robot:
  radius_m: 0.30
  v_lin_mps: 0.5
  v_ang_radps: 0.6
planner:
  strategy: lattice
  coverage_target: 0.95
  seed: 0
  time_budget_s: 20.0
zenoh:
  mode: client
  connect: [tcp/127.0.0.1:7447]
  lease_ms: 2000
revisit:
  deadline_factor: 1.3
  check_interval_s: 1.0
failure:
  goal_timeout_factor: 2.5
  goal_timeout_slack_s: 20.0
  retries: 2
  skip: true
bridge:
  lost_after_s: 3.0
  lost_after_wall_s: 1.0
logging:
  mcap_dir: /var/log/fare-patrol
  rotate_mb: 512
  rotate_s: 3600
  flush_interval_s: 1.0
state_dir: /var/lib/fare-patrol
remote_commands:
  enabled: false                     # enable only with Zenoh ACLs (configs/zenoh/secure-*.json5)
map_watch_interval_s: 5.0
status_interval_s: 1.0
