"""doorpass: learn policies that open a heavy, damped, self-closing pull door and drive through.

The library behind the services: the MuJoCo world (``doorpass.sim``), the expert
(``doorpass.expert``), the episode store (``doorpass.data``), the policies (``doorpass.policy``),
typed configuration (``doorpass.config``) and the robot's vector layouts (``doorpass.layout``).
Importing it registers the Gymnasium environment ``doorpass/DoorPass-v0``.
"""

__version__ = "0.1.0"
