"""doorpass: learn policies that open a heavy, damped, self-closing pull door and drive through.

The library behind the services: the MuJoCo world (``doorpass.sim``), the expert
(``doorpass.expert``), the episode store (``doorpass.data``), the policies (``doorpass.policy``),
typed configuration (``doorpass.config``) and the robot's vector layouts (``doorpass.layout``).
Importing it registers the Gymnasium environment ``doorpass/DoorPass-v0``.
"""

__version__ = "0.1.0"


def _register_env() -> None:
    # Only the entry-point string: MuJoCo is imported when the environment is made.
    import gymnasium

    if "doorpass/DoorPass-v0" not in gymnasium.registry:
        gymnasium.register(id="doorpass/DoorPass-v0", entry_point="doorpass.sim.env:DoorPassEnv")


_register_env()
