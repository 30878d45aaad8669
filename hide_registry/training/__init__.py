"""Training: one shared loop (:mod:`.loop`) with HAC (:mod:`.hac`) and the arm's push trainer
(:mod:`.push_training`) as its specialisations; resumable checkpoints (:mod:`.checkpoint`), the progress
line (:mod:`.progress`) and a run → artifacts export (:mod:`.export`).

Imports run one way: ``training`` uses the layers (``planners``, ``controllers``), the bodies (``agents``)
and the runtime (:mod:`hide.hierarchy`); nothing below imports ``training``.
"""
