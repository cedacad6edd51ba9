# EHL -> dynamics, one per EngagementRequest (tribodyn.core.exchange.PairLubrication plus the
# pair's surface tractions F1, F2 of Eq. 9 and the EHL diagnostics). Arrays lie on
# engagement_position (a copy of the request's unless status says otherwise).

uint8 STATUS_OK = 0
uint8 STATUS_ERROR = 1          # the EHL step failed: see error; the dynamics node stops the run

std_msgs/Header header
string run_id                    # echoes the request
uint32 iteration                 # echoes the request
uint32 attempt                   # echoes the request
string config_digest             # the EHL node's configuration digest
uint8 status
string error                     # one line when status != STATUS_OK
float64[] engagement_position    # s [mesh periods from SAP]
float64[] mesh_damping_ns_per_m  # cm (Eq. 10c) [N s/m]
float64[] sliding_friction_n     # Fs (Eq. 10d) [N]
float64[] rolling_friction_n     # Fr (Eq. 10e) [N]
float64[] f1_n                   # F1 surface traction on the pinion (Eq. 9) [N]
float64[] f2_n                   # F2 surface traction on the gear (Eq. 9) [N]
EhlDiagnostics diagnostics
