"""
A fake motor driver (issue #19 tests): writes every command it receives, with its time.

``python test/fake_driver.py OUT_FILE --ros-args -r __ns:=/<robot>``: subscribes
``motor_voltages`` (``std_msgs/Float64MultiArray``, reliable, volatile, depth 10: what
ros2_control's ``forward_command_controller`` requests) and appends one line per message,
``<CLOCK_MONOTONIC ns at receipt> <u_right> <u_left>``, flushed at once, so the test reads
what a driver would have applied and when.  Exits on SIGINT/SIGTERM.
"""

import signal
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray


def main():
    """Run the fake driver until a signal."""
    out_path = sys.argv[1]
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = rclpy.create_node('fake_driver')
    with open(out_path, 'w', buffering=1) as out:
        def on_command(msg):
            t = time.monotonic_ns()
            out.write(f'{t} ' + ' '.join(repr(float(v)) for v in msg.data) + '\n')

        node.create_subscription(Float64MultiArray, 'motor_voltages', on_command,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop:
            executor.spin_once(timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
