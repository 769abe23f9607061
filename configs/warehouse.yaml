# The shared warehouse map (../shared/maps/warehouse, outside the repo) with a wide camera,
# a peer on a unix socket, and remote commands on (pair with Zenoh access control).
robot_id: wh1
map: ../../shared/maps/warehouse/map.yaml
sensor:
  fov_deg: 120.0
  range_m: 8.0
robot:
  radius_m: 0.25
  v_lin_mps: 0.6
  v_ang_radps: 0.8
planner:
  strategy: lattice
  coverage_target: 0.9
  seed: 1
  heading_step_deg: 30.0
  time_budget_s: 5.0
zenoh:
  file: zenoh/peer-loopback.json5
revisit:
  deadline_factor: 1.5
failure:
  retries: 1
logging:
  mcap_dir: ../out/warehouse/logs
state_dir: ../out/warehouse/state
remote_commands:
  enabled: true
  max_map_bytes: 8388608
