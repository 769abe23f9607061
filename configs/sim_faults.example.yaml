# Fault injection for `fare-patrol sim --faults configs/sim_faults.example.yaml`.
# Every time is SIM time [s]; randomness comes from `seed` (reproducible runs).
seed: 7
drop_outgoing: 0.02        # 2 % of poses, clocks and statuses are never sent
drop_incoming: 0.0         # fraction of goals/cancels ignored
delay_ms: 150              # hold back ...
delay_fraction: 0.1        # ... 10 % of messages (both directions) by 150 ms of sim time
blocked:                   # goals within radius_m fail with "blocked: <name>"
  - {name: loading-dock, x_m: 2.0, y_m: 3.0, radius_m: 0.6}
stalls:                    # the robot stands still (goals stay active)
  - {at_s: 120.0, duration_s: 20.0}
  - {on_goal: 5, duration_s: 10.0}
deaths:                    # token gone, nothing sent or handled, current goal forgotten
  - {at_s: 300.0, down_s: 15.0}
silences:                  # token alive, no pose and no clock
  - {at_s: 200.0, duration_s: 8.0}
