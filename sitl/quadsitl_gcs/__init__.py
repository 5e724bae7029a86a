"""Ground-station helpers for quadsitl: start/stop the daemon, connect
pymavlink and MAVSDK-Python to it, the paper's reference trajectories, and
tracking-error metrics measured from telemetry.

Scripts in `sitl/` import this package after putting `sitl/` on `sys.path`
(they do it themselves, so `python sitl/fly_hover.py` works from anywhere).
"""
