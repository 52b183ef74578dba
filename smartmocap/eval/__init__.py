"""Evaluation: world-aligned errors (``world``) and the paper's metrics plus the peers'
(``metrics``; ``smartmocap evaluate``, docs/EVALUATION.md). The alignments themselves are
geometry (``smartmocap.geometry.align``)."""
