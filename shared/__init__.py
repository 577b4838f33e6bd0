"""doorpass: learn policies that open a heavy, damped, self-closing pull door and drive through.

The library behind the services: the MuJoCo world (``doorpass.sim``), the expert
(``doorpass.expert``), the episode store (``doorpass.data``), the policies (``doorpass.policy``),
typed configuration (``doorpass.config``) and the robot's vector layouts (``doorpass.layout``).
Importing it has no side effects: the Gymnasium environment ``doorpass/DoorPass-v0`` is registered
by ``import doorpass.sim.env``, and MuJoCo's GL backend is chosen when the world is first imported.
"""

__version__ = "0.1.0"
