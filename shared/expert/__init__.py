"""The expert that makes the training data: a stage machine over a task-space scheduler, mink IK for
the arms and lift, and an OSQP MPC for the base (``docs/expert.md``).

Entry points: :func:`doorpass.expert.rollout.run_episode` (one recorded episode, what the collector
runs), :class:`doorpass.expert.rollout.EpisodeRunner` (many episodes on one world) and
:class:`doorpass.expert.stages.DoorExpert` (the controller itself, one action per control step);
``doorpass expert`` (:mod:`doorpass.expert.commands`, :mod:`doorpass.expert.report`) runs it alone.
"""
