"""The tunnel task: a P3-DX inspecting a mining tunnel from sonar (the seed paper).

:class:`~lfdpipe.tasks.tunnel.task.TunnelTask` is registered as ``tunnel``; its config
sections are in :mod:`lfdpipe.tasks.tunnel.config`.
"""
