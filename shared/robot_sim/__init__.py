"""The simulated robot: ``doorpass.sim``'s world driven only through the wire protocol.

It is a robot, not part of any service: it knows the world and the wire (:mod:`doorpass.wire`),
never the policy or the runtime, so what it proves about the gateway holds for a real robot that
speaks the same messages.
"""

from doorpass.robot_sim.link import RobotLink, RobotLinkError
from doorpass.robot_sim.robot import EpisodeResult, SimRobot

__all__ = ["EpisodeResult", "RobotLink", "RobotLinkError", "SimRobot"]
