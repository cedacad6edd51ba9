# Dynamics -> EHL, once per coupling iteration (Eq. 12 loop, DESIGN §3): the state of one tooth
# pair along its engagement from SAP to tip (tribodyn.core.exchange.PairKinematics). In periodic
# steady state every pair follows the same engagement, so one array set serves all pairs.
# Every message carries run_id and iteration: the EHL node answers each (run_id, iteration) once
# and rejects stale, duplicate or malformed requests with a /diagnostics status.

std_msgs/Header header
string run_id                    # unique per run (the dynamics node makes it)
uint32 iteration                 # coupling iteration k, 1-based
uint32 attempt                   # 0 first send, n-th re-request after a reply timeout
string config_json               # the effective configuration (Config.to_json()); the dynamics node owns it
string config_digest             # sha256 hex of config_json (a mismatch is a malformed request)
float64 mesh_frequency_hz        # fm [Hz]; t = s / fm
float64 face_width_m             # [m]
float64[] engagement_position    # s [mesh periods from SAP], strictly increasing
float64[] load_n                 # W_T(s), dynamic normal tooth force of the pair [N] (Eq. 3), >= 0
float64[] r1_m                   # R1(s) pinion radius of curvature at the contact [m]
float64[] r2_m                   # R2(s) [m]
float64[] u1_m_s                 # instantaneous pinion surface velocity [m/s] (Eq. 4a)
float64[] u2_m_s                 # instantaneous gear surface velocity [m/s] (Eq. 4b)
float64[] u1_kinematic_m_s       # nominal R1 w1 [m/s]
float64[] u2_kinematic_m_s       # nominal R2 w2 [m/s]
EhlDiscretization discretization  # the run's last reply's (grid_points 0 at iteration 1): see EhlDiscretization
