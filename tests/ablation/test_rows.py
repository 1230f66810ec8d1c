"""The rows and the budget: each built-in row on the ``small`` and ``paper`` bases, the split of a
step budget into epochs, the auto-mask of the one-phase rows, the user's row files."""

import pytest

from asanet.ablation.rows import (
    BUILTIN_ROWS,
    Budget,
    auto_mask_start_epoch,
    config_differences,
    fit_steps,
    parse_row_argument,
    read_row_file,
    row_values,
    select_rows,
    steps_multiple_error,
)
from asanet.train.config import config_from_dict, config_to_dict, load_config


def small_base() -> dict:
    return config_to_dict(load_config("small", {"data": {"root": "unused"}}))


def values_of(name: str, steps: int = 720, passes: int = 99, base=None) -> dict:
    return row_values(BUILTIN_ROWS[name], base or small_base(), Budget(steps=steps), lambda values: passes)


def test_full_is_the_base_split_into_nine_epochs_of_eighty_steps():
    values = values_of("full")
    differences = config_differences(small_base(), values)
    assert differences == [("schedule.max_steps_per_epoch", 0, 80)]
    config_from_dict(values)  # a valid configuration


def test_one_phase_rows_change_what_they_name_and_keep_the_auto_mask_steps():
    base = small_base()
    for name, pose_network, geometric in (("monodepth2", "resnet", 0.0), ("+geometric", "resnet", 0.1),
                                          ("+asanet", "asanet", 0.1)):
        values = values_of(name)
        assert values["model"]["pose_network"] == pose_network
        assert values["objective"]["geometric_weight"] == geometric
        schedule = values["schedule"]
        assert schedule["phases"] == [1] and schedule["epochs_per_phase"] == [9]
        assert schedule["max_steps_per_epoch"] == 80  # 720 steps in all, as every row
        # the small base's auto-mask comes on with phase 2, after its 5 epochs of phase 1: step 401
        assert schedule["auto_mask_phases"] == [1] and schedule["auto_mask_warmup_steps"] == 400
        assert values["optim"] == base["optim"] and values["data"] == base["data"]
        config_from_dict(values)


def test_the_rows_add_one_part_each():
    names = list(BUILTIN_ROWS)
    assert names == ["monodepth2", "+geometric", "+asanet", "full", "paper"]
    steps = [values_of(name) for name in names[:3]]
    assert [key for key, _, _ in config_differences(steps[0], steps[1])] == ["objective.geometric_weight"]
    assert [key for key, _, _ in config_differences(steps[1], steps[2])] == ["model.pose_network"]


def test_paper_takes_the_papers_objective_and_schedule_at_the_bases_size():
    paper = config_to_dict(load_config("paper"))
    values = values_of("paper")
    assert values["objective"] == paper["objective"]
    assert values["schedule"]["phases"] == [1, 2, 3] and values["schedule"]["auto_mask_phases"] == [1, 2, 3]
    assert values["schedule"]["epochs_per_phase"] == [10, 10, 10]
    assert values["schedule"]["max_steps_per_epoch"] == 24  # 30 epochs of 24 steps: 720
    assert values["optim"]["learning_rate"] == 1e-4 and values["optim"]["lr_decay_epochs"] == 5
    assert values["data"]["size"] == [160, 64] and values["model"] == small_base()["model"]


def test_an_epoch_longer_than_a_pass_becomes_several_epochs_and_keeps_the_proportions():
    fitted = fit_steps({"epochs_per_phase": [5, 1, 3]}, {"lr_decay_epochs": 3}, 1800, steps_per_pass=99)
    # 200 steps per base epoch do not fit a pass of 99: 4 epochs of 50 each
    assert fitted["schedule"]["epochs_per_phase"] == [20, 4, 12]
    assert fitted["schedule"]["max_steps_per_epoch"] == 50
    assert fitted["optim"]["lr_decay_epochs"] == 12 and fitted["epochs_from_base_epoch"] == 4
    warmup = values_of("monodepth2", steps=1800)["schedule"]["auto_mask_warmup_steps"]
    assert warmup == 1000  # still the step at which the base's phase 1 ends


def test_a_step_budget_the_epochs_cannot_split_is_refused_with_valid_ones():
    with pytest.raises(ValueError, match="does not split into the 9 equal epochs"):
        values_of("full", steps=100)
    message = steps_multiple_error(100, {"full": 9, "paper": 30})
    assert "full (9 epochs), paper (30 epochs)" in message and "a multiple of 90, e.g. 90 or 180" in message
    assert steps_multiple_error(720, {"full": 9, "paper": 30}) is None


def test_a_time_budget_sets_the_minutes_and_whole_epochs():
    values = row_values(BUILTIN_ROWS["monodepth2"], small_base(), Budget(minutes=2.5), lambda values: 99)
    assert values["schedule"]["max_minutes"] == 2.5 and values["schedule"]["max_steps_per_epoch"] == 0
    assert values["schedule"]["auto_mask_warmup_steps"] == 5 * 99  # the base's phase 1 of whole epochs


def test_an_auto_mask_that_goes_off_again_cannot_be_repeated_by_one_phase():
    schedule = {"phases": [1, 2, 3], "epochs_per_phase": [2, 1, 3], "auto_mask_phases": [2]}
    with pytest.raises(ValueError, match="then off again"):
        auto_mask_start_epoch(schedule, {"auto_mask": True})
    assert auto_mask_start_epoch(dict(schedule, auto_mask_phases=[2, 3]), {"auto_mask": True}) == 2
    assert auto_mask_start_epoch(dict(schedule, auto_mask_phases=[2, 3]), {"auto_mask": False}) is None
    base = small_base()
    base["objective"]["auto_mask"] = False
    assert values_of("monodepth2", base=base)["schedule"]["auto_mask_phases"] == []


@pytest.mark.parametrize("budget, message", [
    ({}, "give one budget"), ({"steps": 3, "minutes": 1.0}, "give one budget"), ({"steps": 0}, "--steps"),
    ({"minutes": -1.0}, "--minutes"), ({"minutes": float("nan")}, "--minutes"),
])
def test_bad_budgets(budget, message):
    with pytest.raises(ValueError, match=message):
        Budget(**budget)


def test_row_files(tmp_path):
    base = small_base()
    good = tmp_path / "slow.yaml"
    good.write_text("optim: {learning_rate: 1e-5}\n")
    row = read_row_file("slow", good, base)
    assert row.overlay(base) == {"optim": {"learning_rate": 1e-5}} and row.source == str(good)
    assert values_of_row(row, base)["optim"]["learning_rate"] == 1e-5
    cases = {"missing.yaml": None, "unknown.yaml": "optim: {speed: 3}\n", "range.yaml": "optim: {batch_size: 0}\n",
             "list.yaml": "- 1\n", "reserved.yaml": "seed: 3\n", "broken.yaml": "optim: [1\n"}
    messages = {"missing.yaml": "file not found", "unknown.yaml": "unknown field(s) optim.speed",
                "range.yaml": "optim.batch_size", "list.yaml": "expected a mapping",
                "reserved.yaml": "sets seed, which the command sets", "broken.yaml": "not readable as YAML"}
    for name, text in cases.items():
        if text is not None:
            (tmp_path / name).write_text(text)
        with pytest.raises((ValueError, FileNotFoundError)) as error:
            read_row_file("mine", tmp_path / name, base)
        assert str(error.value).startswith(f"--row mine={tmp_path / name}: ") and messages[name] in str(error.value)


def values_of_row(row, base):
    return row_values(row, base, Budget(steps=720), lambda values: 99)


def test_row_arguments_and_selection():
    assert parse_row_argument("slow=rows/slow.yaml")[0] == "slow"
    for text, message in (("slow", "NAME=PATH"), ("=x.yaml", "NAME=PATH"), ("a/b=x.yaml", "letters, digits"),
                          ("full=x.yaml", "built-in row")):
        with pytest.raises(ValueError, match=message):
            parse_row_argument(text)
    assert [row.name for row in select_rows(["full", "monodepth2"], {})] == ["full", "monodepth2"]
    with pytest.raises(ValueError, match="unknown row.* nope; known rows: monodepth2, [+]geometric, [+]asanet, "
                                         "full, paper"):
        select_rows(["full", "nope"], {})
    with pytest.raises(ValueError, match="named twice"):
        select_rows(["full", "full"], {})
