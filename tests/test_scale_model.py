"""The calibration and throughput model (``boss.scale_model``, the part that projects to
hardware we do not have, so a wrong term would go unnoticed): each term, the binding one, the
splits of a node's cores; and benchmarks/scale.py's measurements that feed it."""

import importlib.util
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from boss import scale_model

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))  # spawned processes import `scale` by name
spec = importlib.util.spec_from_file_location("scale", ROOT / "benchmarks" / "scale.py")
scale = importlib.util.module_from_spec(spec)
sys.modules["scale"] = scale  # dataclasses look their module up
spec.loader.exec_module(scale)

COSTS = scale_model.Costs(worker_ms_per_env_step=15.0, learner_ms_per_update=40.0,
                    llm_ms_per_call=600.0, llm_calls_per_episode=0.36,
                    env_steps_per_episode=40.0, updates_per_episode=15.0, envs_per_worker=4,
                    weights_bytes=4_000_000, episode_bytes=200_000)


def test_calibration_divides_each_actors_cpu_time_by_its_work():
    run = {"steady_state": {"cpu_s_by_role": {"worker": 60.0, "learner": 60.0, "llm": 30.0},
                            "env_steps": 4000, "updates": 1500},
           "env_steps": 4000, "episodes": 100, "llm_calls": 36, "llm_service_ms_total": 21600,
           "updates_per_trained_episode": 15.0}
    assert scale_model.calibrate(run, 4_000_000, 200_000, 4) == COSTS


def test_each_term_of_the_model():
    terms = scale_model.model(COSTS, workers=4, replicas=2, cores=2, nodes=3,
                        nic_bytes_per_s=1e9)["terms"]
    llm_ms_per_step = 600 * 0.36 / 40  # 5.4 ms of LLM answer per env step
    assert terms["workers"] == pytest.approx(4 * 1000 / (15 + llm_ms_per_step), abs=0.1)
    assert terms["llm"] == pytest.approx(2 * 1000 / llm_ms_per_step, abs=0.1)
    assert terms["learner"] == pytest.approx(1000 * 40 / (40 * 15), abs=0.1)
    # every episode into the head, every weight version out once to each other node
    assert terms["network"] == pytest.approx(1e9 * 40 / (200_000 + 2 * 4_000_000), abs=0.1)
    cpu_ms_per_step = 15 + 2 * llm_ms_per_step + 40 * 15 / 40
    assert terms["cores"] == pytest.approx(2 * 1000 / cpu_ms_per_step, abs=0.1)


def test_the_binding_term_is_the_smallest_and_moves_as_parts_get_faster():
    assert scale_model.model(COSTS, 1, 1)["binding"] == "workers"
    assert scale_model.model(COSTS, 16, 1)["binding"] == "learner"
    fast_learner = replace(COSTS, learner_ms_per_update=4.0)
    assert scale_model.model(fast_learner, 16, 1)["binding"] == "llm"
    assert scale_model.model(fast_learner, 8, 4)["binding"] == "workers"
    predicted = scale_model.model(COSTS, 16, 1)
    assert predicted["env_steps_per_s"] == min(predicted["terms"].values())


def test_node_tables_give_the_learner_a_core_and_each_replica_its_threads():
    rows = scale_model.node_table(COSTS, cores=16, nodes=1)
    assert [(r["workers"], r["llm_replicas"]) for r in rows] == [(13, 1), (11, 2), (9, 3),
                                                                 (7, 4)]
    assert all("network" not in r["terms"] for r in rows)  # one node: nothing crosses a link
    cluster = scale_model.node_table(COSTS, cores=16, nodes=4)
    assert cluster[0]["workers"] == 61 and all("network" in r["terms"] for r in cluster)


GROUP = scale_model.GroupCosts(gradient_share=0.8, allreduce_ms={2: 3.0, 4: 5.0},
                         gradient_bytes=8_000_000, batch_bytes=1_000_000)


def test_a_learner_group_splits_the_shared_part_and_pays_the_all_reduce():
    assert scale_model.learner_ms_per_update(COSTS, GROUP, 1) == 40.0
    # serial 20 % + a quarter of the shared 80 % + the all-reduce measured for 4 ranks
    assert scale_model.learner_ms_per_update(COSTS, GROUP, 4) == pytest.approx(8 + 8 + 5)
    # across nodes: a ring all-reduce, 2 (N-1)/N of the gradients, plus (N-1)/N of the rows
    over_link = (2 * 3 / 4 * 8_000_000 + 3 / 4 * 1_000_000) / 1e9 * 1000
    assert scale_model.allreduce_ms(GROUP, 4, nodes=4, nic_bytes_per_s=1e9) == pytest.approx(
        over_link)
    terms = scale_model.model(COSTS, 16, 4, learners=4, group=GROUP)["terms"]
    assert terms["learner"] == pytest.approx(1000 * 40 / (21 * 15), abs=0.1)
    with pytest.raises(ValueError, match="no all-reduce measured for 3"):
        scale_model.learner_ms_per_update(COSTS, GROUP, 3)


def test_a_rank_s_gradients_cost_their_fixed_part_whole_and_a_share_of_the_per_row_part():
    """N ranks each differentiate B/N rows, which costs a + b * B/N: with a fixed part a of
    30 % of the update (of the 80 % that is gradients) four ranks save 3/4 of the 50 % per-row
    part only."""
    fixed = replace(GROUP, gradient_fixed_share=0.3)
    assert scale_model.learner_ms_per_update(COSTS, fixed, 4) == pytest.approx(8 + 12 + 20 / 4 + 5)
    assert scale_model.learner_ms_per_update(COSTS, fixed, 1) == 40.0


def test_an_overlapped_all_reduce_is_hidden_by_the_backward_up_to_its_last_bucket():
    overlapped = scale_model.GroupCosts(gradient_share=0.8, allreduce_ms={2: 3.0, 4: 5.0},
                                  gradient_bytes=8_000_000, batch_bytes=1_000_000,
                                  backward_share=0.5, buckets=5)
    # 4 ranks: a backward of 40 ms * 0.5 / 4 = 5 ms, 4/5 of it beside the sums: 4 ms hidden
    assert scale_model.exposed_allreduce_ms(COSTS, overlapped, 4) == pytest.approx(1.0)
    # 2 ranks: a 10 ms backward hides all but the last of 5 buckets
    assert scale_model.exposed_allreduce_ms(COSTS, overlapped, 2) == pytest.approx(3.0 / 5)
    assert scale_model.learner_ms_per_update(COSTS, overlapped, 4) == pytest.approx(8 + 8 + 1)
    assert scale_model.exposed_allreduce_ms(COSTS, GROUP, 4) == 5.0  # one bucket: nothing hidden


def test_a_node_table_gives_every_learner_rank_a_core():
    rows = scale_model.node_table(COSTS, cores=16, nodes=4, learners=4, group=GROUP)
    assert rows[0]["workers"] == 64 - 4 - 2 and rows[0]["learners"] == 4


def test_the_all_reduce_is_measured_between_processes():
    measured = scale.measure_allreduce(1000, world_sizes=(2,), repeats=3)
    assert set(measured) == {2} and measured[2] > 0


def test_real_two_rank_updates_are_timed_alone_one_bucket_and_overlapped(household_checkpoint):
    measured = scale.measure_group_overlap(household_checkpoint, updates=5, bucket_bytes=4096)
    assert measured["alone_ms"] > 0 and measured["one_bucket_ms"] > 0
    assert measured["overlapped_buckets"] > 1
    assert measured["exposed_overlapped_ms"] == pytest.approx(
        measured["overlapped_ms"] - measured["alone_ms"], abs=0.01)
    split = scale.measure_update_split(household_checkpoint, repeats=3)
    assert 0 < split["backward_share"] < split["gradient_share"] < 1
    assert 0 <= split["gradient_fixed_share"] <= split["gradient_share"]
    rows = split["gradient_ms_by_rows"]
    assert list(rows) == sorted(rows, reverse=True) and len(rows) >= 3
