import numpy as np
import pytest

from smartmocap.io.tracking import TrackingConfig, track_indices, track_subject


def _template(rng, K=25):
    return rng.uniform([-0.25, -0.9], [0.25, 0.9], size=(K, 2))  # a person ~1.8 units tall


def _pose(template, center, height, conf):
    xy = center + template * height
    return np.concatenate([xy, np.full((len(template), 1), conf)], 1).astype(np.float32)


def _scene(T=60, seed=0):
    """Subject walking right; a distractor that is often bigger and more confident."""
    rng = np.random.default_rng(seed)
    tpl_s, tpl_d = _template(rng), _template(rng)
    subject, distractor = [], []
    for t in range(T):
        subject.append(_pose(tpl_s, np.array([300.0 + 4 * t, 500.0]), 300.0, 0.7))
        bigger = t % 4 == 0  # the distractor walks closer to the camera every fourth frame
        distractor.append(_pose(tpl_d, np.array([1300.0 - 3 * t, 520.0]), 420.0 if bigger else 200.0,
                                0.9 if bigger else 0.5))
    return subject, distractor, rng


def _by_size(people):
    return max(people, key=lambda p: np.ptp(p[:, 1]) * p[:, 2].mean())


def test_keeps_subject_despite_bigger_distractor_and_swapped_order():
    subject, distractor, rng = _scene()
    people = []
    for s, d in zip(subject, distractor):
        people.append([s, d] if rng.random() < 0.5 else [d, s])
    # the frame-by-frame "largest person" choice is wrong in many frames, the subject in frame 0
    assert sum(_by_size(p) is not s for p, s in zip(people, subject)) >= 15
    assert _by_size(people[0]) is not subject[0]
    out = track_subject(people)
    assert out.shape == (60, 25, 3) and out.dtype == np.float32
    np.testing.assert_array_equal(out, np.stack(subject))


def test_unseen_subject_gives_zero_confidence_not_the_distractor():
    subject, distractor, _ = _scene()
    people = [[d] if 20 <= t < 25 else [d, s] for t, (s, d) in enumerate(zip(subject, distractor))]
    people[40] = []  # nobody at all
    idx = track_indices(people)
    expected = np.array([-1 if 20 <= t < 25 or t == 40 else 1 for t in range(60)])
    np.testing.assert_array_equal(idx, expected)
    out = track_subject(people)
    assert (out[20:25, :, 2] == 0).all() and (out[40] == 0).all()
    np.testing.assert_array_equal(out[25:40], np.stack(subject[25:40]))


def test_reacquires_after_long_gap():
    rng = np.random.default_rng(1)
    tpl = _template(rng)
    cfg = TrackingConfig(max_gap=10)
    people = [[_pose(tpl, np.array([300.0 + 2 * t, 500.0]), 300.0, 0.8)] for t in range(20)]
    people += [[] for _ in range(15)]
    # the subject comes back far away from where it was last seen
    people += [[_pose(tpl, np.array([1500.0 + 2 * t, 500.0]), 300.0, 0.8)] for t in range(20)]
    idx = track_indices(people, cfg)
    np.testing.assert_array_equal(idx, [0] * 20 + [-1] * 15 + [0] * 20)
    # without the re-acquisition the far-away return would not pass the gate
    assert (track_indices(people, TrackingConfig(max_gap=100))[35:] == -1).all()


def test_subject_appearing_late_and_nobody():
    rng = np.random.default_rng(2)
    tpl = _template(rng, 17)
    people = [[] for _ in range(5)] + [[_pose(tpl, np.array([400.0, 400.0]), 200.0, 0.9)] for _ in range(5)]
    out = track_subject(people)
    assert (out[:5] == 0).all() and np.allclose(out[5:, :, 2], 0.9)
    assert track_subject([[], []], num_keypoints=17).shape == (2, 17, 3)
    with pytest.raises(ValueError, match="num_keypoints"):
        track_subject([[], []])
