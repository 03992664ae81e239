"""The frame-skill family: an arm's sub-tasks learned relative to named task frames (TP-GMM).

:class:`~lfdpipe.tasks.frameskill.task.FrameSkillTask` is registered as ``frameskill``;
a robot of this family is a config file (``configs/reach.toml``), its sections are in
:mod:`lfdpipe.tasks.frameskill.config`. ``[scene] kind`` names the cell the arm works
in (:mod:`lfdpipe.tasks.frameskill.cells`): the family's ``tabletop`` or a registered
one, such as the skim's ``dross_bath``.
"""
