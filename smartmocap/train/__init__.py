"""Training infrastructure shared by the priors and the keypoint regressor.

- :mod:`~smartmocap.train.loop`: the one training loop (:class:`~smartmocap.train.loop.LoopConfig`,
  :func:`~smartmocap.train.loop.start_run`, :func:`~smartmocap.train.loop.train_loop`; DDP,
  resume, NaN/inf stop);
- :mod:`~smartmocap.train.task`: the task interface the loop calls
  (:class:`~smartmocap.train.task.TrainTask`);
- :mod:`~smartmocap.train.checkpoint`: the checkpoint dict format and the class-based
  save/load of models (:class:`~smartmocap.train.checkpoint.Checkpointable`);
- :mod:`~smartmocap.train.run_files`: the run directory (``log.csv``, ``loss.png``).
"""
