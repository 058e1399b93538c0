# Default structure: a truncated octagon on the leader's back.
# Sides are numbered k = 0..sides-1 with the outward normal at 360*k/sides deg
# from the robot's forward axis (counter-clockwise, z up); the five rear sides
# (90, 135, 180, 225, 270 deg) carry codes. face_index = position in `faces`.
# Marker id = robot_id * 5 + face_index. Lengths in metres.
name: truncated_octagon
sides: 8
faces: [2, 3, 4, 5, 6]
face_width: 0.10      # polygon side length = panel width
face_height: 0.10
code_size: 0.08       # black square of the code (AprilTag "tag size")
center_height: 0.20   # face centres above the leader's ground point
family: tag36h11
robot_ids: [0, 1, 2, 3]
min_margin_cells: 1.0 # white quiet zone of at least one code cell
