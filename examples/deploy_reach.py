"""Drive with the reach skill: a log's frames and /ee_pose replayed at their real rate.

    python examples/deploy_reach.py [LOG] [MODEL] [--fast]

LOG: a ROS 2 MCAP with /tf_static (the object and goal frames) and /ee_pose (default:
the first sample demonstration); MODEL: a model name or folder (default: the one `make
example-reach` fits in runs/reach). The skill plans for the frames with the first pose
and then gives, tick by tick, the next target for the arm's controller.
--fast: no waiting between poses.
"""

import sys
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lfdpipe.policy import ToolObservation, load_policy

args = [a for a in sys.argv[1:] if a != "--fast"]
log = args[0] if args else "datasets/reach/initial/demo_000.mcap"
policy = load_policy(args[1] if len(args) > 1 else "reach-tpgmm", "configs/reach.toml")
policy.reset()
frames, t0, started, shown = {}, None, None, -1
with open(log, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for _, channel, _, msg in reader.iter_decoded_messages(topics=["/tf_static", "/ee_pose"]):
        if channel.topic == "/tf_static":  # world -> object, world -> goal (wxyz)
            for tf in msg.transforms:
                p, q = tf.transform.translation, tf.transform.rotation
                frames[tf.child_frame_id] = [p.x, p.y, p.z, q.w, q.x, q.y, q.z]
            continue
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        t0, started = t0 or t, started or time.monotonic()
        if "--fast" not in sys.argv:  # the log's own rate, as the arm's state arrives
            time.sleep(max(0.0, (t - t0) - (time.monotonic() - started)))
        p, first = msg.pose.position, t == t0
        d = policy.act(ToolObservation(t - t0, [p.x, p.y, p.z], frames if first else None))
        if (d.tick % 10 == 0 or d.done) and d.tick != shown:
            x, y, z, shown = *d.target_m, d.tick
            print(
                f"{d.t_s:6.2f} s  {d.subtask:<9} target {x:+.3f} {y:+.3f} {z:+.3f} m  "
                f"sigma {d.covariance.trace() ** 0.5 * 1000:5.1f} mm  off {d.mahalanobis:.1f}"
            )
        if d.done:
            break
