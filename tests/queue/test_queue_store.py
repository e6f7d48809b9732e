"""The queue persists in SQLite: a restarted Master reads its works back and resumes them."""

import msgspec

from magarro.agents.queue_store import QueueStore, new_work
from magarro.ontology.farm import FrameRange, FrameState, SubmitWork, WorkState
from magarro.ontology.rendering import BlobRef, WorkRequest

REF = BlobRef(url="http://127.0.0.1:1/blobs/" + "a" * 64, sha256="a" * 64, size=10)


def _submit(work_id, priority=0, frames=None):
    return SubmitWork(request=WorkRequest(work_id=work_id, scene=REF), priority=priority,
                      frames=frames, frame_scenes=(REF,) * len(frames.frames()) if frames else ())


def test_works_come_back_in_submission_order_running_ones_queued_again(tmp_path):
    store = QueueStore(tmp_path / "queue.sqlite3")
    first = new_work(_submit("w-a", 5, FrameRange(first=1, last=3)), seq=store.next_seq())
    store.save(first)
    second = new_work(_submit("w-b"), seq=store.next_seq())
    store.save(second)
    first.state = WorkState.RUNNING
    first.frames[0] = msgspec.structs.replace(first.frames[0], state=FrameState.DONE,
                                              output_png=REF)
    first.frames[1] = msgspec.structs.replace(first.frames[1], state=FrameState.RUNNING)
    store.save(first)
    store.close()

    again = QueueStore(tmp_path / "queue.sqlite3").load()
    assert [w.work_id for w in again] == ["w-a", "w-b"]
    resumed = again[0]
    assert resumed.state is WorkState.QUEUED and resumed.priority == 5
    assert [f.state for f in resumed.frames] == [FrameState.DONE, FrameState.WAITING,
                                                 FrameState.WAITING]
    assert resumed.frames[0].output_png == REF
    assert resumed.submit == first.submit
    assert again[1].seq > resumed.seq


def test_a_work_without_frames_is_one_frame(tmp_path):
    work = new_work(_submit("w-c"), seq=1)
    assert work.frame_numbers == [0]
