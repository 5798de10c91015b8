# tilt3d's front-strip verdict (docs/system.md §9): may the robot drive on?
# Once per 40 ms cycle, from the 100 x 10-cell strip in front of the robot.

uint8 FREE=0
uint8 OBSTACLE=1
uint8 UNKNOWN=2

# Stamp of the cycle's scan; frame = the map frame.
std_msgs/Header header
# FREE, OBSTACLE or UNKNOWN.
uint8 state
# Largest height difference to a neighbour inside the strip, cm (Eq. 13).
float32 worst_gradient_cm
# Cells of the strip with obstacle memory >= 1 / unknown / known.
uint16 obstacle_cells
uint16 unknown_cells
uint16 known_cells
# True when this cycle overran and far-cell smoothing was skipped.
bool degraded
# Sequence number of the scan the verdict is of.
uint64 scan_seq
