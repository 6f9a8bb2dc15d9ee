"""Object catalogue, user objects from TOML and selection strings."""

from __future__ import annotations

from pathlib import Path

import pytest

from slipmpc.data.collect import GRIP_SCALE_RANGE
from slipmpc.sim.objects import (
    ALL_OBJECTS,
    GENTLE_GRIP_MARGIN,
    SAFE_FORCE_RANGE,
    TEST_OBJECTS,
    TRAIN_OBJECTS,
    ObjectSpec,
    ObjectSpecError,
    default_safe_force,
    get_object,
    load_objects_toml,
    resolve_objects,
)


def test_catalogue_has_the_papers_ten_train_and_three_test_objects() -> None:
    assert len(TRAIN_OBJECTS) == 10
    assert sorted(TEST_OBJECTS) == ["Carrs", "CupASoup", "Domino"]
    assert not set(TRAIN_OBJECTS) & set(TEST_OBJECTS)
    for o in ALL_OBJECTS.values():
        assert 0.01 <= o.size[1] <= 0.075  # fits the gripper
        assert 0.05 <= o.mass <= 1.0
        # silicone on printed, varnished or matte board
        assert 0.5 <= o.friction <= 0.7
        # contents that settled lower the centre of mass (or leave it), never raise it much
        assert o.com_offset[2] <= 0.005
        assert o.safe_force is not None  # every catalogue packet states its safe force
        assert SAFE_FORCE_RANGE[0] <= o.max_grip_force <= SAFE_FORCE_RANGE[1]


def test_gentle_grasp_is_the_least_holding_force_with_a_margin() -> None:
    domino = get_object("Domino")  # 0.5 kg, μ 0.6
    assert domino.gentle_grip_force == pytest.approx(1.4 * 0.5 * 9.81 / (2 * 0.6))
    assert GENTLE_GRIP_MARGIN == 1.4
    # two pads of friction μ F each carry the weight m g at F = m g / (2 μ)
    for o in ALL_OBJECTS.values():
        least = o.mass * 9.81 / (2.0 * o.friction)
        assert o.gentle_grip_force == pytest.approx(max(1.0, GENTLE_GRIP_MARGIN * least))
        # the firmest grasp a collection draws (2× gentle) never crushes a catalogue packet
        assert GRIP_SCALE_RANGE[1] * o.gentle_grip_force < o.max_grip_force
    # never below 1 N (a feather-light box)
    feather = ObjectSpec("Feather", (0.08, 0.05, 0.15), 0.02, friction=1.0)
    assert feather.gentle_grip_force == 1.0
    # the firmer the skin's grip (higher μ), the gentler the grasp
    slick = ObjectSpec("Slick", (0.08, 0.05, 0.15), 0.3, friction=0.5)
    grippy = ObjectSpec("Grippy", (0.08, 0.05, 0.15), 0.3, friction=0.7)
    assert grippy.gentle_grip_force < slick.gentle_grip_force
    # never above the safe force: a heavy packet that needs nearly all of it to hold
    tight = ObjectSpec("Tight", (0.08, 0.05, 0.15), 0.62, friction=0.45, safe_force=9.0)
    least = 0.62 * 9.81 / (2 * 0.45)
    assert least < 9.0 < GENTLE_GRIP_MARGIN * least
    assert tight.gentle_grip_force == 9.0


def test_safe_force_defaults_to_the_packets_density() -> None:
    tea = ObjectSpec("Tea", (0.08, 0.05, 0.15), 0.25)  # 417 kg/m³
    assert tea.safe_force is None
    assert tea.max_grip_force == default_safe_force(tea.size, tea.mass) == 30.8
    assert default_safe_force((0.1, 0.05, 0.2), 0.01) == 10.5  # a hollow panel, 10 kg/m³
    assert default_safe_force((0.1, 0.05, 0.1), 0.6) == 40.0  # sugar-dense: capped
    given = ObjectSpec("Tea", (0.08, 0.05, 0.15), 0.25, safe_force=12.0)
    assert given.max_grip_force == 12.0
    assert given.to_attrs()["safe_force"] == 12.0
    assert tea.to_attrs()["safe_force"] == 30.8
    assert get_object("Kleenex").max_grip_force == 8.0  # a tissue box dents easily
    for bad in (4.9, 60.1, float("nan")):
        with pytest.raises(ObjectSpecError, match="safe_force"):
            ObjectSpec("Tea", (0.08, 0.05, 0.15), 0.25, safe_force=bad)


def test_default_friction_is_printed_carton() -> None:
    assert ObjectSpec("Tea", (0.08, 0.05, 0.15), 0.25).friction == 0.6
    assert (
        ObjectSpec.from_mapping({"name": "T", "size": [0.08, 0.05, 0.15], "mass": 0.2}).friction
        == 0.6
    )


def test_names_are_forgiving_about_case_and_separators() -> None:
    assert get_object("cup-a-soup") is TEST_OBJECTS["CupASoup"]
    assert get_object("Ravita Thins").name == "RavitaThins"


def test_unknown_name_lists_valid_names() -> None:
    with pytest.raises(ObjectSpecError, match="unknown object 'Teapot'") as exc:
        get_object("Teapot")
    for name in ALL_OBJECTS:
        assert name in str(exc.value)


def test_resolve_sets_and_lists() -> None:
    assert [o.name for o in resolve_objects("test")] == list(TEST_OBJECTS)
    assert len(resolve_objects("all")) == 13
    assert [o.name for o in resolve_objects("Rice, Domino")] == ["Rice", "Domino"]
    assert len(resolve_objects("train,Rice")) == 10  # duplicates collapse
    with pytest.raises(ObjectSpecError, match="empty object selection"):
        resolve_objects(" , ")


def test_toml_single_and_many(tmp_path: Path) -> None:
    one = tmp_path / "one.toml"
    one.write_text('name = "Tea"\nsize = [0.08, 0.05, 0.15]\nmass = 0.25\n')
    (tea,) = load_objects_toml(one)
    assert tea == ObjectSpec("Tea", (0.08, 0.05, 0.15), 0.25)
    many = tmp_path / "many.toml"
    many.write_text(
        '[[object]]\nname = "A"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\n'
        "com_offset = [0.0, 0.0, -0.02]\nfriction = 0.4\nsafe_force = 18.5\n"
        '[[object]]\nname = "B"\nsize = [0.1, 0.04, 0.2]\nmass = 0.3\n'
    )
    objs = resolve_objects(f"Rice,{many}")
    assert [o.name for o in objs] == ["Rice", "A", "B"]
    assert objs[1].com_offset == (0.0, 0.0, -0.02)
    assert objs[1].friction == 0.4
    assert objs[1].max_grip_force == 18.5
    # a file written before safe_force existed still loads, with the density's default
    assert objs[2].safe_force is None
    assert objs[2].max_grip_force == default_safe_force((0.1, 0.04, 0.2), 0.3)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('name = "X"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\ncolour = "red"\n', "allowed keys"),
        ('name = "X"\nsize = [0.08, 0.05, 0.15]\n', r"missing required key\(s\) \['mass'\]"),
        ('name = "X"\nsize = [0.08, 0.05]\nmass = 0.2\n', "exactly 3 entries"),
        ('name = "X"\nsize = [0.08, 0.12, 0.15]\nmass = 0.2\n', "fit the gripper"),
        ('name = "X"\nsize = [0.08, 0.05, 0.15]\nmass = nan\n', "finite"),
        (
            'name = "X"\nsize = [0.08, 0.05, 0.15]\nmass = "heavy"\n',
            r"mass must be a finite number in \[0.01, 2.0\] kg, got 'heavy'",
        ),
        ('name = "X"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\nfriction = 5.0\n', "friction"),
        (
            'name = "X"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\ncom_offset = [0, 0, 0.2]\n',
            "inside the box",
        ),
        (
            'name = "X"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\nsafe_force = 100.0\n',
            r"safe_force = 100.0 N must lie in \[5.0, 60.0\] N",
        ),
        (
            'name = "X"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\nsafe_force = "soft"\n',
            r"safe_force must be a finite number in \[\d",
        ),
        ("name = \n", "not valid TOML"),
        ('[[object]]\nname = "A"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\n[x]\n', "no other"),
    ],
)
def test_bad_toml_specs_are_rejected_with_a_clear_message(
    tmp_path: Path, text: str, message: str
) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ObjectSpecError, match=message):
        load_objects_toml(p)


def test_missing_toml_file_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        resolve_objects(str(tmp_path / "nope.toml"))


def test_names_that_differ_only_in_case_or_punctuation_are_one_object(tmp_path: Path) -> None:
    # A TOML "domino" beside the catalogue's Domino was accepted as a second object, which
    # the train/test split and get_object would then have confused with the first.
    mine = tmp_path / "dom.toml"
    mine.write_text('name = "domino"\nsize = [0.08, 0.05, 0.15]\nmass = 1.5\nfriction = 0.1\n')
    with pytest.raises(ObjectSpecError, match="has the name of the catalogue's 'Domino'"):
        resolve_objects(f"test,{mine}")
    assert [o.name for o in resolve_objects("Domino,domino,DOMINO")] == ["Domino"]


def test_names_are_compared_by_letters_and_digits_in_any_script(tmp_path: Path) -> None:
    two = tmp_path / "two.toml"
    two.write_text(
        '[[object]]\nname = "杯子"\nsize = [0.08, 0.05, 0.15]\nmass = 0.2\n'
        '[[object]]\nname = "盒子"\nsize = [0.08, 0.05, 0.15]\nmass = 0.3\n'
    )
    assert [o.name for o in resolve_objects(str(two))] == ["杯子", "盒子"]
    with pytest.raises(ObjectSpecError, match="with a letter or digit"):
        ObjectSpec("!!!", (0.08, 0.05, 0.15), 0.2)
