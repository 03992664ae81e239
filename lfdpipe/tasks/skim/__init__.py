"""The skim task: an arm skimming dross off a zinc bath with TP-GMM (the seed thesis).

:class:`~lfdpipe.tasks.skim.task.SkimTask` is registered as ``skim``; its config
sections are in :mod:`lfdpipe.tasks.skim.config`.
"""
