"""The tunnel seed's plugins for the reactive family (``configs/tunnel.toml``).

The seed paper's P3-DX inspecting a mining tunnel is a config of the reactive family;
what is the tunnel's own is registered by name: the ``tunnel`` scene layout
(:mod:`lfdpipe.tasks.tunnel.layout`) and the ``tunnel_route`` demonstrator, the
paper's teleoperator (:mod:`lfdpipe.tasks.tunnel.demonstrator`, its route:
:mod:`lfdpipe.tasks.tunnel.route`), which drives the family's robot in the family's
simulator.
"""
