"""Training-side reference models (PyTorch, scikit-learn) and their export to the C++ core.

Importing this package needs the ``train`` extra (torch, scikit-learn) only for the modules that
use them: ``agpt.learning.nets`` (torch), ``agpt.learning.stability`` (scikit-learn),
``agpt.learning.export``.

The modules, by job:

* ``train`` (``agpt-train``): configuration, ``train_all``, the command line; ``sets`` (episode
  features and the three training sets), ``train_report`` (its report), ``fit`` (the
  per-model trainers), ``nets`` (the torch models).
* ``stability``: the stability estimator; ``stages`` (its input stages and mixture fit),
  ``selection`` (the model-selection search), ``stacking`` (combining the candidates),
  ``thresholds`` (the threshold choice).
* ``export`` (``agpt-export-weights``): placeholders and the command line; ``model_file`` (the
  metadata every model file shares, the atomic write), ``nets_file`` and ``stability_file``
  (the per-model writers).
* ``table`` (``agpt-train stability``): a stability estimator from a CSV table; ``table_eval``
  (its records and grouped cross-validation), ``table_report`` (its report).
"""
