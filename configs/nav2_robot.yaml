# A Nav2 robot: the daemon speaks NavigateToPose itself over Zenoh (docs/nav2.md), here to
# an rmw_zenoh robot (ROS 2 Jazzy) whose zenohd router listens on tcp/127.0.0.1:7447; for a
# DDS robot behind zenoh-bridge-ros2dds set flavour: ros2dds (and bridge_namespace if the
# bridge has one). The ROS map is the map source: it is saved to state_dir/maps/ and
# planned; `map` is patrolled until it arrives (a missing file: the daemon waits for it).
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
  time_budget_s: 20.0
patrol:
  xy_tolerance_m: 0.20               # no larger than Nav2's goal checker (xy 0.25 m default)
  yaw_tolerance_rad: 0.20            # (yaw 0.25 rad default): its SUCCEEDED comes first
zenoh:
  mode: client
  connect: [tcp/127.0.0.1:7447]
  lease_ms: 2000
failure:
  goal_timeout_factor: 2.5
  goal_timeout_slack_s: 30.0         # Nav2's recoveries (spin, back up, clear costmaps) take time
bridge:
  kind: nav2
  lost_after_s: 5.0
  lost_after_wall_s: 1.0
  nav2:
    flavour: rmw_zenoh
    namespace: /                     # the Nav2 nodes' ROS namespace, e.g. /bot1
    domain_id: 0                     # ROS_DOMAIN_ID
    distro: jazzy
    action: navigate_to_pose
    frame_id: map
    pose_source: amcl_pose           # amcl_pose | tf | feedback
    map_topic: map                   # null: plan `map` only
    behavior_tree: ""                # "": bt_navigator's default tree
    use_sim_time: false              # true for Gazebo / Isaac Sim (follow /clock)
logging:
  mcap_dir: /var/log/fare-patrol
state_dir: /var/lib/fare-patrol
