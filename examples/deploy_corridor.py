"""Drive with the corridor policy: a log's /scan replayed at its real rate through act().

    python examples/deploy_corridor.py [LOG] [MODEL] [--fast]

LOG: a ROS 2 MCAP with /scan (default: the first sample demonstration); MODEL: a model
name or folder (default: the one `make example-corridor` fits in runs/corridor). On the
robot the scans come from the driver's subscription instead and the command goes to
/cmd_vel; everything between is this loop. --fast: no waiting between scans.
"""

import sys
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lfdpipe.policy import RangeScan, load_policy

args = [a for a in sys.argv[1:] if a != "--fast"]
log = args[0] if args else "datasets/corridor/initial/run_000.mcap"
policy = load_policy(args[1] if len(args) > 1 else "corridor-policy", "configs/corridor.toml")
policy.reset()
t0 = started = None
with open(log, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for _, _, _, scan in reader.iter_decoded_messages(topics=["/scan"]):
        t = scan.header.stamp.sec + scan.header.stamp.nanosec * 1e-9
        t0, started = t0 or t, started or time.monotonic()
        if "--fast" not in sys.argv:  # the log's own rate, as a sensor gives it
            time.sleep(max(0.0, (t - t0) - (time.monotonic() - started)))
        d = policy.act(RangeScan(t - t0, scan.ranges))
        if d.decided:
            warn = "  DEVIATION" if d.deviation_warning else ""
            print(
                f"{d.decision_t_s:7.2f} s  {d.action:<10} v {d.linear_mps:+.2f} m/s  "
                f"w {d.angular_rps:+.3f} rad/s  p {d.probability:.2f}{warn}"
            )
