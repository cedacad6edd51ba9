"""tribodyn.core: the solver library (numpy/scipy/numba, no ROS)."""
from .kernel_cache import configure as _configure_kernel_cache

# before any module of the package defines a cached numba kernel (kernel_cache's docstring says why)
KERNEL_CACHE_DIR = _configure_kernel_cache()
