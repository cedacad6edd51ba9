# EHL solution diagnostics at the EHL time steps (the reply's ehl_engagement_position).
# NaN where the teeth are apart (no EHL solve there).
float64[] h_min_m                     # minimum film thickness [m]
float64[] h_central_m                 # central film thickness [m]
float64[] p_max_pa                    # maximum pressure [Pa]
float64[] asperity_load_fraction      # share of the load carried at contact (h <= 0) nodes [-]
float64[] load_balance_error          # relative load-balance error [-]
bool[] in_contact                     # False where W_T ~ 0
uint32 grid_points                    # spatial grid points
float64 dx_m                          # grid spacing [m]
float64 dt_s                          # time step [s]
float64 solve_time_s                  # wall time of the EHL step [s]
string friction_form                  # "paper" (eta*/h Couette, Eq. 7-8) or "eyring"
string notes                          # solver notes, "; "-joined
