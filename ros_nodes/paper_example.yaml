# Parameters of the tribodyn node suite for the paper's example (Li & Kahraman 2013, Tables 1-2:
# T1 = 340 N m, 90 C, smooth surfaces, fm = 3000 Hz).
#   python -m tribodyn.ros_nodes.<node> --ros-args --params-file ros_nodes/paper_example.yaml
# Unset operating parameters (mesh_frequency_hz, rq_um, temperature_c, torque_nm) come from
# config_file (or the built-in paper example when config_file is "").
/tribodyn/dynamics:
  ros__parameters:
    config_file: ""
    overrides: [""]              # SECTION.KEY=VALUE, e.g. "dynamics.positions_per_cycle=256"
    mesh_frequency_hz: 3000.0
    torque_nm: 340.0
    temperature_c: 90.0
    rq_um: 0.0
    coupled: true
    reply_timeout_s: 30.0
    max_attempts: 20
    wait_for_subscribers: 1
    wait_timeout_s: 30.0
    exit_after_run: false

/tribodyn/ehl:
  ros__parameters:
    snapshots: 5
    reply_cache: 4
    heartbeat_period_s: 2.0
    wait_for_reply_subscribers: 1
    wait_timeout_s: 10.0

/tribodyn/sensor_publisher:
  ros__parameters:
    sample_rate_hz: 51200.0
    block_size: 1024
    duration_s: 2.0
    real_time_factor: 1.0
    noise_std_force_n: 0.0
    noise_std_dte_m: 0.0
    noise_seed: 0
    wrench_rate_hz: 500.0
    wait_for_subscribers: 0
    wait_timeout_s: 10.0

/tribodyn/recorder:
  ros__parameters:
    output: ""                   # "" = recordings/tribodyn-<UTC time>.mcap
    flush_period_s: 1.0
    chunk_size: 262144

/tribodyn/rerun_bridge:
  ros__parameters:
    output: ""                   # "" = recordings/tribodyn-<UTC time>.rrd
    spawn_viewer: false
