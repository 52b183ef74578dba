"""Motion data pipeline: BVH import with retargeting (``bvh``, ``retarget``), AMASS clips
(``amass``) and the training windows of the priors (``windows``)."""
