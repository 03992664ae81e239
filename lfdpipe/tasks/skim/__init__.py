"""The skim seed's cell of the frame-skill family: the dross bath (the seed thesis).

``configs/skim.toml`` is a frame-skill config (``task = "frameskill"``); its ``[scene]
kind = "dross_bath"`` names :data:`~lfdpipe.tasks.skim.task.DROSS_BATH`, whose config
sections are in :mod:`lfdpipe.tasks.skim.config`.
"""
