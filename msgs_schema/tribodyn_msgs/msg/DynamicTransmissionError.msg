# Stamped dynamic transmission error samples eps_d = r1 theta1 + y1 - r2 theta2 - y2 [m].
# header.stamp is the sim time of dte_m[0]; dte_m[i] is at stamp + i / sample_rate_hz.
std_msgs/Header header
string run_id
uint64 sequence
float64 sample_rate_hz
float64[] dte_m
