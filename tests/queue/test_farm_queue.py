"""The Master's queue without a platform: a real MasterAgent, constructed but not connected, and
its FarmQueue on a real SQLite file (submit, control, status, what a restart reads back)."""

import msgspec
import pytest

from magarro.agents.master import MasterAgent, Services
from magarro.ontology.farm import (
    Action, FrameRange, FrameState, QueueQuery, SubmitWork, WorkState,
)
from magarro.ontology.rendering import BlobRef, WorkRequest

REF = BlobRef(url="http://127.0.0.1:1/blobs/" + "b" * 64, sha256="b" * 64, size=10)
SERVICES = Services(df="df@localhost", analyst="analyst@localhost",
                    blackboard="blackboard@localhost", repository_url="http://127.0.0.1:1")


def _master(state_dir) -> MasterAgent:
    return MasterAgent("master@localhost", "secret", services=SERVICES, blobs=None,
                       state_dir=state_dir)


def _submit(work_id, priority=0, frames=None, scenes=None):
    count = len(frames.frames()) if frames else 0
    return SubmitWork(request=WorkRequest(work_id=work_id, scene=REF, scene_name="anim.xml"),
                      priority=priority, frames=frames,
                      frame_scenes=(REF,) * (count if scenes is None else scenes))


def test_control_of_an_unknown_work_or_a_state_that_forbids_it_names_why(tmp_path):
    queue = _master(tmp_path).queue
    with pytest.raises(ValueError, match="unknown work 'w-none'"):
        queue.control("w-none", Action.CANCEL)
    queue.submit(_submit("w-a"))
    with pytest.raises(ValueError, match="cannot resume a work that is queued"):
        queue.control("w-a", Action.RESUME)


def test_a_submit_whose_frames_and_scenes_disagree_or_whose_id_is_queued_is_refused(tmp_path):
    queue = _master(tmp_path).queue
    with pytest.raises(ValueError, match="2 frame scenes for 3 frames"):
        queue.submit(_submit("w-b", frames=FrameRange(first=1, last=3), scenes=2))
    queue.submit(_submit("w-b"))
    with pytest.raises(ValueError, match="work w-b is already queued"):
        queue.submit(_submit("w-b"))


def test_status_orders_by_submission_and_says_what_a_queued_work_waits_for(tmp_path):
    queue = _master(tmp_path).queue
    queue.submit(_submit("w-low", priority=0))
    queue.submit(_submit("w-high", priority=9, frames=FrameRange(first=1, last=5, step=2)))
    queue.control("w-low", Action.PAUSE)
    status = queue.status()
    assert [w.work_id for w in status.works] == ["w-low", "w-high"]
    low, high = status.works
    assert (low.state, low.waiting_for) == (WorkState.PAUSED, "paused")
    assert [f.frame for f in high.frames] == [1, 3, 5] and high.waiting_for == "a free slot"
    assert high.output.endswith("outputs/w-high")
    assert [w.work_id for w in queue.status(QueueQuery(work_id="w-high")).works] == ["w-high"]


def test_retry_of_a_cancelled_work_keeps_its_finished_frames_and_a_restart_reads_it_back(
        tmp_path):
    queue = _master(tmp_path).queue
    work = queue.submit(_submit("w-c", frames=FrameRange(first=1, last=2)))
    work.frames[0] = msgspec.structs.replace(work.frames[0], state=FrameState.DONE,
                                             output_png=REF)
    assert queue.control("w-c", Action.CANCEL) is WorkState.CANCELLED
    assert [f.state for f in work.frames] == [FrameState.DONE, FrameState.CANCELLED]
    assert queue.control("w-c", Action.RETRY) is WorkState.QUEUED
    assert [f.state for f in work.frames] == [FrameState.DONE, FrameState.WAITING]
    queue.store.close()

    again = _master(tmp_path).queue.works["w-c"]
    assert again.state is WorkState.QUEUED and again.frames[0].output_png == REF
    assert [f.state for f in again.frames] == [FrameState.DONE, FrameState.WAITING]
