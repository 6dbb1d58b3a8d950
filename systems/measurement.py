"""The layout of one measurement of the leader, as both sensor blocks hold it in their state
and put it on their ports: waist (x m, y m, heading rad) W, feet (lx, ly, rx, ry m) W, and
the status [valid 0/1, sample time s]."""

WAIST = slice(0, 3)  # `measured_waist_pose`
FEET = slice(3, 7)  # `measured_feet`
STATUS = slice(7, 9)  # `measurement_status`
VALID = 7
SIZE = 9
PORTS = (("measured_waist_pose", WAIST), ("measured_feet", FEET), ("measurement_status", STATUS))
