# The converged (or stopped) coupled solution of one run, published by the dynamics node with
# reliable + transient-local QoS so late joiners (sensor publisher, recorder, dashboards) get it.
# rms values follow the paper's definition (sqrt of the sum of squared harmonic amplitudes 1..Q).

std_msgs/Header header
string run_id
string config_digest
string config_json               # the effective configuration (tribodyn config show --json)
bool converged
uint32 iterations
float64 tolerance                # e of Eq. 12
float64[] residual_history       # sum|Wm^k - Wm^(k-1)| / sum|Wm^k| per iteration
float64 mesh_frequency_hz
uint32 harmonics                 # Q
float64 dte_rms_m
float64 fby_rms_n
float64 fbx_rms_n
float64 cm_max_ns_per_m
float64 contact_loss             # fraction of the mesh cycle with the teeth apart
float64 solve_wall_s             # wall time of the whole coupled solve [s]
string summary_json              # CoupledResult.summary() as JSON (every figure, stated units)
string error                     # why the run stopped when it did not converge (empty otherwise)
# The periodic steady response over one mesh cycle (what the sensor publisher streams).
float64[] cycle_position         # tau in [0, 1) [mesh periods]
float64[] dte_m                  # eps_d
float64[] fbx1_n
float64[] fby1_n
float64[] fbx2_n
float64[] fby2_n
float64[] mesh_force_n           # Wm
# Per tooth pair over the cycle (row-major [pair][position], pairs rows, 0 out of contact).
uint32 pairs
float64[] pair_tooth_force_n        # W_T
float64[] pair_sliding_friction_n   # Fs
float64[] pair_rolling_friction_n   # Fr
float64[] pair_mesh_damping_ns_per_m  # cm
