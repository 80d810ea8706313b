"""A gated acquisition node (docs/guide.md, section 4): follows the breathing phase and the respiratory gate of a
run with the contact-force hold (``fixture.hold.mode = force``) and prints each opening and closing of the gate,
with the phase at that moment and the diagnostics' hold status. Run with the same ROS_DOMAIN_ID as the run."""

import math
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Bool, Float64

seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 25.0
rclpy.init()
node = rclpy.create_node("lab_gate")
state = {"phase": math.nan, "gate": None, "t0": None, "opened": None, "hold": None}


def on_phase(m: Float64) -> None:
    state["phase"] = m.data


def on_gate(m: Bool) -> None:
    now = time.time()
    if state["t0"] is None:
        state["t0"] = now
    if m.data != state["gate"]:
        if state["gate"] is not None:
            t = now - state["t0"]
            if m.data:
                state["opened"] = now
                print(f"{t:7.3f} s  gate open    phase {state['phase']:.3f}")
            else:
                held = now - state["opened"] if state["opened"] is not None else math.nan
                print(f"{t:7.3f} s  gate closed  phase {state['phase']:.3f}  (open {held:.3f} s)")
        state["gate"] = m.data


def on_diag(m: DiagnosticArray) -> None:
    for s in m.status:
        if s.name.endswith(": hold"):
            state["hold"] = {kv.key: kv.value for kv in s.values}


node.create_subscription(Float64, "/powersteer/breathing/phase", on_phase, 100)
node.create_subscription(Bool, "/powersteer/breathing/gate", on_gate, 100)
node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
t_end = time.time() + seconds
while time.time() < t_end:
    rclpy.spin_once(node, timeout_sec=0.1)
if state["hold"] is not None:
    h = state["hold"]
    print(f"last hold status: target {h['target_n']} N, force {h['force_n']} N, phase {h['phase']}, gate {h['gate']}")
node.destroy_node()
rclpy.shutdown()
