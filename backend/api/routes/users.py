"""Accounts (administrators only): list, add, change role, disable, set a password.

Passwords follow the rules of ``backend.auth.password_problem``; a 422 names the rule.
Hashing runs in the verify pool, like a login. Every change is audited.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, status
from sqlalchemy import select

from backend import auth
from backend.api.deps import AdminDep, SessionDep
from backend.audit import audit
from backend.db import session_scope
from backend.errors import NotFoundError
from backend.models import Experimenter, LoginSession
from backend.schemas.auth import UserCreate, UserPublic, UserUpdate

router = APIRouter(prefix="/users", tags=["users"])


def user_public(experimenter: Experimenter) -> UserPublic:
    return UserPublic(
        username=experimenter.username,
        role=experimenter.role,
        active=experimenter.is_active,
        created_at=experimenter.created_at.isoformat(),
    )


def _rule_error(field: str, message: str) -> HTTPException:
    return HTTPException(
        status.HTTP_422_UNPROCESSABLE_CONTENT,
        [{"loc": ["body", field], "msg": message, "type": "account_rule"}],
    )


@router.get("")
def list_users(who: AdminDep, db: SessionDep) -> list[UserPublic]:
    """Every account with its role and whether it is active."""
    return [
        user_public(e) for e in db.scalars(select(Experimenter).order_by(Experimenter.username))
    ]


@router.post("", status_code=201)
async def create_user(body: UserCreate, request: Request, who: AdminDep) -> UserPublic:
    """Add an account (409 if the name is taken)."""
    if not auth.USERNAME_PATTERN.fullmatch(body.username):
        raise _rule_error(
            "username", "a lowercase letter, then lowercase letters, digits, _.- (2-32)"
        )
    problem = auth.password_problem(body.password, body.username)
    if problem:
        raise _rule_error("password", problem)
    factory = request.app.state.session_factory

    def create() -> UserPublic | None:
        with session_scope(factory) as db:
            taken = select(Experimenter).where(Experimenter.username == body.username)
            if db.scalar(taken) is not None:
                return None
            experimenter = auth.create_experimenter(db, body.username, body.password, body.role)
            audit(db, who.actor, "user.add", f"user:{body.username}", role=body.role)
            return user_public(experimenter)

    try:
        created = await request.app.state.verify_pool.run(create)
    except auth.PoolFullError as error:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS, str(error), headers={"Retry-After": "1"}
        ) from error
    if created is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "an account with that name exists already")
    return created


@router.patch("/{username}")
async def update_user(
    username: str, body: UserUpdate, request: Request, who: AdminDep
) -> UserPublic:
    """Change an account's role, disable or enable it, or set a new password (its logins
    end when it is disabled or gets a new password). One's own role and activity stay."""
    if body.password is not None:
        problem = auth.password_problem(body.password, username)
        if problem:
            raise _rule_error("password", problem)
    if username == who.username and (body.role is not None or body.active is not None):
        raise HTTPException(
            status.HTTP_409_CONFLICT, "an administrator cannot change their own role or activity"
        )
    factory = request.app.state.session_factory

    def update() -> UserPublic:
        with session_scope(factory) as db:
            experimenter = db.scalar(select(Experimenter).where(Experimenter.username == username))
            if experimenter is None:
                raise NotFoundError("no such account")
            changes: dict = {}
            if body.role is not None and body.role != experimenter.role:
                changes["role"] = body.role
                experimenter.role = body.role
            if body.active is not None and body.active != experimenter.is_active:
                changes["active"] = body.active
                experimenter.is_active = body.active
            if body.password is not None:
                changes["credential_reset"] = True
                experimenter.password_hash = auth.hash_password(body.password)
            if changes.get("active") is False or changes.get("credential_reset"):
                for login in db.scalars(
                    select(LoginSession).where(LoginSession.experimenter_id == experimenter.id)
                ):
                    login.revoked = True
            if changes:
                audit(db, who.actor, "user.update", f"user:{username}", **changes)
            return user_public(experimenter)

    try:
        return await request.app.state.verify_pool.run(update)
    except auth.PoolFullError as error:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS, str(error), headers={"Retry-After": "1"}
        ) from error
