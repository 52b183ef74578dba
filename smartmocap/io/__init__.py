"""Readers and writers: keypoint JSON folders, cameras.yaml, calibration imports, result.npz."""
