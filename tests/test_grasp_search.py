"""The grasp synthesis's searches (assets/grasps.py SynthConfig.search): "close", the default, is unchanged by the
option; "contact" makes a grasp that presses the part against the palm. CPU MuJoCo only, a few seconds."""

from __future__ import annotations

import numpy as np

from assets import grasps, object_set


def test_close_search_is_unchanged():
    # the candidates the code before SynthConfig.search made from this seed: the second is the first valid goal
    obj, _ = object_set.sample_object("knife", 0, 0)
    synth = grasps.GraspSynthesizer(obj)
    rng = np.random.default_rng([0, 1, 0])
    assert synth.attempt(rng, "handle") is None
    goal = synth.attempt(rng, "handle")
    assert goal is not None
    np.testing.assert_allclose(goal.obj_pos, [0.01445936, -0.02702334, 0.08707203], atol=1e-6)
    np.testing.assert_allclose(goal.hold_ctrl[3], 0.49371725, atol=1e-6)


def test_contact_search_presses_the_part_against_the_palm():
    obj, _ = object_set.sample_object("mug", 0, 0)
    synth = grasps.GraspSynthesizer(obj, grasps.SynthConfig(search="contact", contact_samples=4, contact_refine=2))
    with synth._quiet():
        hold = synth.contact_grasp(np.random.default_rng(0), "body")
    assert hold.shape == (20,) and np.all(hold >= synth.act_lo) and np.all(hold <= synth.act_hi)
    _, palm, *_ = synth._contact_tables()
    body = [synth.model.geom(f"object_part{i}").id for i, p in enumerate(obj.parts) if p.label == "body"]
    assert min(synth._distance(g, body)[0] for g in palm) < grasps.CONTACT_DISTANCE  # the palm touches the body


def test_balance_reduces_the_net_wrench_on_the_held_object():
    # SynthConfig.balance: the hold targets move until the hand's contacts on the object, held at its pose, push it
    # less; off by default
    assert grasps.SynthConfig().balance == 0
    obj, _ = object_set.sample_object("mug", 0, 0)
    synth = grasps.GraspSynthesizer(obj, grasps.SynthConfig(search="contact"))
    with synth._quiet():
        hold = synth.contact_grasp(np.random.default_rng(0), "body")
        pose = synth.data.qpos[synth.obj_qpos:synth.obj_qpos + 7].copy()
        start = synth.data.qpos.copy()
        synth._pinned(hold, 40)
        before = np.linalg.norm(synth.contact_wrench())
        synth.data.qpos[:], synth.data.qvel[:] = start, 0
        balanced = synth.balance(hold, 2)
        after = np.linalg.norm(synth.contact_wrench())
    assert after < 0.75 * before and np.all(np.abs(balanced - hold) <= 0.3 + 1e-9)
    np.testing.assert_array_equal(synth.data.qpos[synth.obj_qpos:synth.obj_qpos + 7], pose)


def test_contact_search_finds_a_valid_grasp_on_an_apple():
    # the contact search holds about half of the apple candidates (results/grasp_yield_grip.md; the close search
    # none of 200: results/grasp_yield.md)
    obj, _ = object_set.sample_object("apple", 1, 0)
    synth = grasps.GraspSynthesizer(obj, grasps.SynthConfig(search="contact"))
    goal = synth.attempt(np.random.default_rng(0), "body")
    assert goal is not None, synth.last_report
    assert synth.recheck(goal.obj_pos, goal.obj_quat, goal.hand_joints, goal.hold_ctrl)["valid"]


def test_build_falls_back_to_the_contact_search_where_closing_in_place_finds_none(tmp_path):
    # an apple: the close search finds none in 200 candidates (results/grasp_yield.md); with the fallback the
    # build's goals come from the contact search, and are counted as such (meta.json's goal_yield)
    from assets import build

    obj, _ = object_set.sample_object("apple", 1, 0)
    intents = {"use": ("body",)}
    for fallback, goals in ((0, 0), (4, 1)):
        preset = build.Preset(per_category=1, goals_per_intent=1, max_attempts=2, contact_fallback=fallback)
        (tmp_path / str(fallback)).mkdir()
        out = build._object_goals(0, obj, "apple", 0, preset, tmp_path / str(fallback), intents=intents)
        assert len(out["intent"]) == goals and int(out["contact_goals"]) == goals
        assert 2 < int(out["attempts"]) <= 2 + fallback or fallback == 0
    synth = grasps.GraspSynthesizer(obj)  # what the fallback found holds under the close search's own re-check
    assert synth.recheck(out["obj_pos"][0], out["obj_quat"][0], out["hand_joints"][0], out["hold_ctrl"][0])["valid"]


def test_the_contact_fallback_leaves_the_close_candidates_as_a_build_without_it(tmp_path, monkeypatch):
    # the fallback draws from a stream of its own: every close candidate of an object (every intent's) is what a
    # build without the fallback draws, so the goals `close` finds are the same with it (and the default data set,
    # built without it, is unchanged)
    from assets import build

    draws = []

    def attempt(self, rng, label):  # records each candidate's first draw; no candidate holds
        draws.append((self.config.search, label, float(rng.random())))

    monkeypatch.setattr(grasps.GraspSynthesizer, "attempt", attempt)
    obj, _ = object_set.sample_object("apple", 1, 0)
    runs = {}
    for fallback in (0, 2):
        draws.clear()
        preset = build.Preset(per_category=1, goals_per_intent=1, max_attempts=3, contact_fallback=fallback)
        (tmp_path / str(fallback)).mkdir()
        build._object_goals(0, obj, "apple", 0, preset, tmp_path / str(fallback),
                            intents={"use": ("body",), "hold": ("body",)})
        runs[fallback] = list(draws)
    assert [d for d in runs[2] if d[0] == "close"] == runs[0] and len(runs[0]) == 6
    assert [d[0] for d in runs[2]].count("contact") == 4  # two per intent, between them
