"""``asanet train``'s warning where the learning-rate drop spans the whole run."""

from asanet.train import load_config
from asanet.train.commands import decay_covers_the_run


def small(epochs_per_phase: list, phases: list, **optim) -> object:
    return load_config("small", {"schedule": {"phases": phases, "epochs_per_phase": epochs_per_phase},
                                 "optim": optim})


def test_a_run_shorter_than_the_decay_is_warned_with_both_rates():
    warning = decay_covers_the_run(small([2], [1]))  # small: lr 2e-4, the last 3 epochs at a tenth
    assert "optim.lr_decay_epochs (3) covers all 2 epochs" in warning
    assert "(2e-05, not 0.0002)" in warning and "below 2" in warning


def test_no_warning_where_some_epochs_train_at_the_full_rate():
    assert decay_covers_the_run(small([5, 1, 3], [1, 2, 3])) == ""  # the preset's own 9 epochs
    assert decay_covers_the_run(small([2], [1], lr_decay_epochs=1)) == ""
    assert decay_covers_the_run(small([2], [1], lr_decay_epochs=0)) == ""
    assert decay_covers_the_run(small([2], [1], lr_decay_factor=1.0)) == ""  # no drop at all
