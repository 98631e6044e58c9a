"""An rclpy node on its own context, spun by its own executor in its own thread.

The stage's thread only publishes (which never waits on a subscriber) and reads what the callbacks
left under a lock; DDS discovery, reception and deserialisation happen on the spinning thread.
rclpy's own signal handlers are off: the stage process's signals belong to the runtime.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import rclpy
from pydantic import BaseModel, ConfigDict, Field
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

QosName = Literal["sensor", "reliable", "latched"]


class QosConfig(BaseModel):
    """A topic's QoS: `sensor` (best effort, so it matches any publisher), `reliable`, or `latched`
    (reliable, transient local: a late subscriber gets the last message)."""

    model_config = ConfigDict(extra="forbid")
    sensors: QosName = "sensor"  # images, camera_info, odometry
    commands: QosName = "reliable"  # cmd_vel
    depth: int = Field(default=5, ge=1)  # messages kept per topic


def qos(name: QosName, depth: int = 5) -> QoSProfile:
    if name == "sensor":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
    if name == "reliable":
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class RosNode:
    """`node` to create publishers and subscriptions on, then `start()`; `close()` ends it all."""

    def __init__(self, name: str, domain_id: int | None = None, executor: Literal["single", "events"] = "single"):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        if executor == "events":
            from rclpy.experimental import EventsExecutor
            self.executor: Any = EventsExecutor(context=self.context)
        else:
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.error: BaseException | None = None  # what stopped the spinning thread, if anything did
        self._thread = threading.Thread(target=self._spin, name=f"rclpy-{name}", daemon=True)

    def start(self) -> None:
        if not self._thread.is_alive():
            self._thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:
            pass
        except BaseException as exc:  # the stage's next step raises it: a dead bridge must not look alive
            if self.context.ok():
                self.error = exc

    def subscribe(self, msg_type: type, topic: str, callback: Callable[[Any], None], profile: QoSProfile) -> Any:
        return self.node.create_subscription(msg_type, topic, callback, profile)

    def publisher(self, msg_type: type, topic: str, profile: QoSProfile) -> Any:
        return self.node.create_publisher(msg_type, topic, profile)

    def now(self) -> float:
        """The ROS clock (the system clock), s: what stamps the messages this node sends."""
        return time.time()

    def close(self) -> None:
        if not self.context.ok():
            return
        try:
            self.executor.shutdown(timeout_sec=1.0)
        finally:
            self.node.destroy_node()
            self.context.try_shutdown()
            if self._thread.is_alive():
                self._thread.join(timeout=2.0)
