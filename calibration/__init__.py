"""Hand-eye calibration of the cell's fixed cameras (ChArUco board on the flange).

Depends only on the ``drivers`` interfaces.
"""
