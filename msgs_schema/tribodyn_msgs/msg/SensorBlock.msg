# A batch of virtual-sensor samples at a fixed rate. header.stamp is the sim time of the first
# sample; sample i of channel c is at stamp + i / sample_rate_hz and is samples[i * n + c] with
# n = len(channel_names) (row-major). sequence counts blocks from 0 on each stream, so a
# subscriber detects any lost block.
std_msgs/Header header
string run_id
uint64 sequence
uint64 first_sample_index        # index of the first sample since the stream started
float64 sample_rate_hz
string[] channel_names           # e.g. fbx1, fby1, fbx2, fby2, dte
string[] channel_units           # e.g. N, N, N, N, m
float64[] samples
