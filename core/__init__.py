"""tribodyn.core: the solver library (numpy/scipy/numba, no ROS)."""
