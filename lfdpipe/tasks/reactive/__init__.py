"""The reactive family: a mobile robot's range sensor -> sector features -> one of its actions.

:class:`~lfdpipe.tasks.reactive.task.ReactiveTask` is registered as ``reactive``; a
robot of this family is a config file (``configs/corridor.toml``), its sections are in
:mod:`lfdpipe.tasks.reactive.config`.
"""
