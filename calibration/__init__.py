"""Hand-eye calibration of the cell's fixed cameras (eye-to-hand, ChArUco board in the gripper).

Depends only on the ``drivers`` interfaces (the motion comes in as a callback). The pieces:

- ``board``: the board spec (``6x8:30:22:DICT_4X4_50``), its image, its nominal mount on the tool.
- ``board_poses`` / ``reach``: diverse board poses in the camera's view, facing it, reachable
  from a hub pose along the path the arm will take.
- ``capture`` / ``noise``: move, settle, capture, detect; the sim's image and robot pose noise.
- ``detection``: ``cv2.aruco.CharucoDetector`` + ``solvePnP``; rejects weak views.
- ``handeye``: every OpenCV hand-eye and robot-world/hand-eye solver, the most consistent one
  refined jointly; its docstring states the eye-to-hand direction conventions once.
- ``intrinsics``: ChArUco intrinsics against the factory's, with warnings.
- ``result`` / ``verify`` / ``session``: the versioned result file, the morning check, one run.

Frames follow ``drivers.poses``: T_base_camera is the camera's pose in the arm base frame,
T_base_tcp the tool's, T_tcp_board the board's on the tool, T_camera_board the detected board.
"""
