"""A kind that no compiled dispatch knows raises where a compiled loop is entered, naming its family, the kind
given and the kinds there are; it never falls through to another law, filter, plant or sensor."""

import dataclasses

import numpy as np
import pytest

import biotrack
from biotrack.control.bioinspired import Bioinspired
from biotrack.plants.kinematic import KinematicPlant
from biotrack.sim import kinds
from biotrack.specs import Spec, check_kind

SHORT = {"T": 0.2}


def _with_kind(component, kind):
    """A copy of a built-in component whose spec has the kind ``kind`` (its parameters as they were; None: no spec)."""
    params = component.spec.params

    class Other(type(component)):
        @property
        def spec(self):
            return None if kind is None else Spec(kind, params)

        if isinstance(component, KinematicPlant):  # the plant protocol's object methods, never reached: the kind is refused first
            start = step = pose = record = None

    return Other(**{f.name: getattr(component, f.name) for f in dataclasses.fields(component) if f.init})


def _message(family, kind):
    there = ", ".join(f"{code} \\({name}\\)" for name, code in sorted(kinds.KINDS[family].items(), key=lambda item: item[1]))
    return f"the compiled cycle has no {family} of kind {kind}: its {family} kinds are {there}$"


def test_a_law_of_no_known_kind_raises_naming_the_kinds():
    sc = biotrack.load_scenario("line-noise", SHORT)
    with pytest.raises(ValueError, match=_message("law", 7)):
        biotrack.simulate(sc, controller=_with_kind(sc.controller.build(), 7))


def test_a_filter_of_no_known_kind_raises_naming_the_kinds():
    sc = biotrack.load_scenario("line-noise", SHORT)
    with pytest.raises(ValueError, match=_message("filter", 5)):
        biotrack.simulate(sc, filter=_with_kind(sc.build_filter(), 5))


def test_a_plant_of_no_known_kind_raises_naming_the_kinds():
    sc = biotrack.load_scenario("line-noise", SHORT)
    plant = _with_kind(sc.plant, 4)
    with pytest.raises(ValueError, match=_message("plant", 4)):
        biotrack.simulate(sc, plant=plant)  # the compiled loop
    with pytest.raises(ValueError, match=_message("plant", 4)):
        biotrack.simulate(sc, plant=plant, controller=_with_kind(sc.controller.build(), None))  # the object loop's compiled world


def test_a_sensor_of_no_known_kind_raises_naming_the_kinds():
    with pytest.raises(ValueError, match=_message("sensor", 3)):
        kinds.check_kinds(sensor=3)
    assert kinds.KINDS["sensor"] == {"thesis": -1, "pose": 0, "position": 1, "landmarks": 2}


def test_the_tracker_and_the_environment_refuse_an_unknown_kind(monkeypatch):
    sc = biotrack.load_scenario("line-noise", SHORT)
    with pytest.raises(ValueError, match=_message("law", 9)):
        biotrack.Tracker(sc.reference, _with_kind(sc.controller.build(), 9), sc.filter.build(sc.noise), dt=sc.dt)
    from biotrack.gym import TrackingEnv

    monkeypatch.setattr(Bioinspired, "spec", property(lambda self: Spec(9, np.zeros(5))))
    with pytest.raises(ValueError, match=_message("law", 9)):
        TrackingEnv("line-noise", overrides=SHORT)


def test_the_checker_takes_integers_of_the_family_alone():
    assert check_kind("plant", np.int64(2), kinds.PLANT_KINDS) == 2
    for kind in (True, 1.0, "1", None, -1):
        with pytest.raises(ValueError, match="the compiled cycle has no plant of kind"):
            check_kind("plant", kind, kinds.PLANT_KINDS)


def test_every_built_in_kind_is_known():
    """Each family's kinds are those its components' specs give (a new kind added to a dispatch is added here too)."""
    sc = biotrack.load_scenario("line-noise", SHORT)
    laws = {"backstepping": biotrack.control.Backstepping(), "bioinspired": Bioinspired(),
            "sliding_mode": biotrack.control.SlidingMode(), "feedback_linearization": biotrack.control.FeedbackLinearization()}
    assert {name: law.spec.kind for name, law in laws.items()} == kinds.LAW_KINDS
    filters = {name: biotrack.load_scenario("line-noise", {"filter.type": name}).build_filter().spec.kind for name in ("none", "ukf", "ekf")}
    assert filters == kinds.FILTER_KINDS
    assert sc.plant.spec.kind == kinds.PLANT_KINDS["kinematic"] and isinstance(sc.plant, KinematicPlant)
