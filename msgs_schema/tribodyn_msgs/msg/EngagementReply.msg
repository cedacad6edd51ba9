# EHL -> dynamics, one per EngagementRequest. The lubrication the dynamics needs
# (tribodyn.core.exchange.PairLubrication: cm, Fs, Fr) lies on the request's engagement_position;
# the surface tractions F1, F2 (Eq. 9) and the diagnostics lie on the EHL solver's own time steps
# (ehl_engagement_position), exactly as tribodyn.core.ehl.EngagementResult holds them.

uint8 STATUS_OK = 0
uint8 STATUS_ERROR = 1          # the EHL step failed: see error; the dynamics node stops the run
uint8 STATUS_IN_PROGRESS = 2    # heartbeat while solving (no arrays): the request arrived, wait on

std_msgs/Header header
string run_id                    # echoes the request
uint32 iteration                 # echoes the request
uint32 attempt                   # echoes the request
string config_digest             # echoes the request
uint8 status
string error                     # one line when status == STATUS_ERROR
float32 progress                 # fraction of the EHL time steps done (STATUS_IN_PROGRESS)
float64[] engagement_position    # s [mesh periods from SAP], the request's positions
float64[] mesh_damping_ns_per_m  # cm (Eq. 10c) [N s/m]
float64[] sliding_friction_n     # Fs (Eq. 10d) [N]
float64[] rolling_friction_n     # Fr (Eq. 10e) [N]
float64[] ehl_engagement_position  # s at the EHL time steps [mesh periods]
float64[] f1_n                   # F1 surface traction on the pinion (Eq. 9a) [N], on ehl_engagement_position
float64[] f2_n                   # F2 surface traction on the gear (Eq. 9b) [N]
EhlDiagnostics diagnostics
EhlDiscretization discretization  # the grid and time steps this engagement used (grid_points 0: none kept)
