"""augment: segment hand-view photos and composite them onto noisy backgrounds.

Modules, each with one job:

* :mod:`augment.segment`   - fast classical segmentation on a black curtain + quality report
* :mod:`augment.masks`     - mask cache on disk, hand-made overrides, review export
* :mod:`augment.transforms` - composable transforms (``Sample`` in and out), backgrounds
* :mod:`augment.pipeline`  - the study's pipeline: ``AugmentConfig``, ``augment_one``,
  ``augment_batch`` (the pure per-batch function a dataset build maps over workers)
* :mod:`augment.preview`   - contact sheets of augmented images with their boxes

Boxes are pascal_voc integer pixels with x_max / y_max EXCLUSIVE (docs/augment.md).
"""
