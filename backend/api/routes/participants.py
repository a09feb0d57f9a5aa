"""Participants: registration with a counterbalanced sequence, and their progress."""

from __future__ import annotations

from fastapi import APIRouter

from backend import sessions
from backend.api.deps import ExperimenterDep, ReaderDep, SessionDep
from backend.api.routes.studies import get_study
from backend.errors import NotFoundError
from backend.models import Participant
from backend.schemas.studies import ParticipantCreate, ParticipantPublic

router = APIRouter(tags=["participants"])


def participant_public(participant: Participant) -> ParticipantPublic:
    protocol = sessions.study_protocol(participant.study)
    ps = participant.session
    replaced = None
    if participant.replaces_id is not None:
        for other in participant.study.participants:
            if other.id == participant.replaces_id:
                replaced = other.code
    return ParticipantPublic(
        id=participant.id,
        study_id=participant.study_id,
        code=participant.code,
        sequence_index=participant.sequence_index,
        sequence_label=protocol.sequences[participant.sequence_index].label,
        session_id=ps.id,
        state=ps.state,
        stop_reason=ps.stop_reason,
        trials_done=sum(t.status in ("completed", "ended_early") for t in ps.trials),
        trials_ended_early=sum(t.status == "ended_early" for t in ps.trials),
        trials_total=len(ps.trials),
        replaces=replaced,
    )


@router.get("/studies/{study_id}/participants")
def list_participants(study_id: int, who: ReaderDep, db: SessionDep) -> list[ParticipantPublic]:
    """Participants of a study with sequence and progress."""
    study = get_study(db, study_id)
    return [participant_public(p) for p in sorted(study.participants, key=lambda p: p.id)]


@router.post("/studies/{study_id}/participants", status_code=201)
def create_participant(
    study_id: int, body: ParticipantCreate, who: ExperimenterDep, db: SessionDep
) -> ParticipantPublic:
    """Register a participant; the least-used sequence is assigned (ties: lowest index), and
    a withdrawn participant's sequence is reused so the balance is kept."""
    study = get_study(db, study_id)
    participant = sessions.create_participant(db, study, body.code, who.actor)
    db.commit()
    return participant_public(participant)


@router.get("/participants/{participant_id}")
def read_participant(
    participant_id: int, who: ExperimenterDep, db: SessionDep
) -> ParticipantPublic:
    """One participant."""
    participant = db.get(Participant, participant_id)
    if participant is None:
        raise NotFoundError(f"no participant {participant_id}")
    return participant_public(participant)
