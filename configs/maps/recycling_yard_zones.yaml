# Zones of the bundled map configs/maps/recycling_yard.yaml (map frame, metres; docs/zones.md).
zones:
  # the two westmost material bays hold batteries and shredder residue: see them every 5 min
  - name: battery_bays
    polygon: [[3.2, 1.1], [11.0, 1.1], [11.0, 6.0], [3.2, 6.0]]
    revisit_deadline_s: 300
  # the office building: seen on the normal loop, no deadline of its own
  - name: office
    polygon: [[2.5, 16.2], [17.05, 16.2], [17.05, 27.5], [2.5, 27.5]]
keepout:
  # the forklift lane from the container aisle to the east fence: may be looked at, never driven
  - name: forklift_lane
    polygon: [[29.4, 12.6], [39.0, 12.6], [39.0, 13.8], [29.4, 13.8]]
