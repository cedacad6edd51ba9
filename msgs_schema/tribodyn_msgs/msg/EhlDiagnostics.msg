# EHL solution diagnostics along the engagement (same points as the reply's engagement_position).
float64[] h_min_m                     # minimum film thickness [m]
float64[] h_central_m                 # central film thickness [m] (empty if the solver does not report it)
float64[] p_max_pa                    # maximum pressure [Pa]
float64[] asperity_load_fraction      # share of the load carried at contact (h <= 0) nodes [-]
float64 solve_time_s                  # wall time of the EHL step [s]
uint32 time_steps                     # transient time steps used
string friction_form                  # "paper" (eta*/h Couette, Eq. 7-8) or "eyring"
