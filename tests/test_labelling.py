"""course_lib.labelling: the reader-as-annotator session and the widget's callbacks."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from course_lib import active_reward, labelling  # noqa: E402


def _oracle(session, w):
    a, b = session.pairs[session.query]
    u = w @ (session.Phi[a] - session.Phi[b])
    return "A" if u > 0 else "B" if u < 0 else "tie"


def test_session_is_seeded_and_immutable():
    s = labelling.start_session(3)
    t = labelling.start_session(3)
    np.testing.assert_array_equal(s.states, t.states)
    assert s.query == t.query and s.answers == ()
    s2 = labelling.answer(s, "A")
    assert s.answers == () and s2.answers == (1.0,) and s2.asked == (s.query,)
    assert s2.query != s.query
    assert labelling.answer(t, "A").query == s2.query  # same seed, same answers: same next query
    with pytest.raises(ValueError, match="choice"):
        labelling.answer(s, "C")


def test_queries_are_chosen_by_information_gain():
    s = labelling.start_session(1)
    ig = active_reward.expected_information_gain(s.posterior, s.psi)
    assert s.query == int(np.argmax(ig))
    s = labelling.answer(s, "B")
    ig = active_reward.expected_information_gain(s.posterior, s.psi)
    ig[list(s.asked)] = -np.inf
    assert s.query == int(np.argmax(ig))


def test_a_consistent_reader_is_learned():
    w = np.array([0.0, 1.0, -1.0, -0.3])
    s = labelling.start_session(0)
    for _ in range(15):
        s = labelling.answer(s, _oracle(s, w))
    w_hat, R, pi = labelling.estimate(s)
    assert w_hat @ w / np.linalg.norm(w) > 0.9
    np.testing.assert_allclose(pi.sum(1), 1.0)
    assert R.shape == (25,)


def test_widget_callbacks_work_when_called_directly():
    pytest.importorskip("ipywidgets")
    ui = labelling.labelling_widget(seed=2)
    first = ui.session.query
    after = ui.click("A")
    assert after is ui.session and after.answers == (1.0,) and after.asked == (first,)
    ui.click("tie")
    assert ui.session.answers == (1.0, 0.5)
    assert len(ui.widget.children) == 3
    fresh = ui.reset()
    assert fresh.answers == () and fresh.query == first
    plt.close("all")


def test_drawing_does_not_fail_and_labels_the_trajectories():
    s = labelling.start_session(0)
    fig, axes = plt.subplots(1, 4)
    labelling.draw_query(s, axes[:2])
    labelling.draw_estimate(s, axes[2:])
    assert axes[0].get_title().startswith("trajectory A")
    assert "0 answers" in axes[2].get_title()
    plt.close(fig)
