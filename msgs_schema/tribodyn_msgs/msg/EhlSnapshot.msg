# Pressure and film thickness along x at one engagement position (for dashboards), published by
# the EHL node for a few positions of each iteration's engagement.
std_msgs/Header header
string run_id
uint32 iteration
float64 engagement_position      # s [mesh periods from SAP]
float64 load_n                   # W_T at this position [N]
float64[] x_m                    # position across the contact, 0 at the contact point [m]
float64[] pressure_pa            # p(x) [Pa]
float64[] film_m                 # h(x) [m]
