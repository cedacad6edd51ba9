# The EHL grid and time steps of one rough engagement (tribodyn.core.ehl.EngagementDiscretization).
# The EHL node returns the one it used in each EngagementReply and the dynamics node sends the run's
# last one back with the next EngagementRequest, so the Eq. 12 loop iterates one discrete EHL map
# even across a restart of the EHL node. grid_points == 0: none (the EHL node chooses; smooth
# engagements never keep one). The EHL node keeps it only while it fits (ehl.DISCRETIZATION_MARGIN).
float64 amax_m          # Hertz half-width defining the domain -2.5 amax .. 1.5 amax [m], > 0
uint32 grid_points      # spatial grid points, >= 3 (0: none)
uint32 steps            # time intervals of the engagement, >= 1
float64 t_start_s       # engagement time span [s]
float64 t_end_s         # [s], > t_start_s
bool rough              # chosen for rough surfaces
