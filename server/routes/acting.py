"""``/v1/sessions`` and ``/v1/act``: a composed agent acting one control step per call (see hide.server.app).

The agent's work (planning on a replan, the controller's forward pass) runs in the worker pool under
the request's time budget, through the one acting code path (``HierarchicalAgent``).
"""

from __future__ import annotations

import contextlib
from functools import partial
from typing import Any

import numpy as np
from fastapi import APIRouter, Request
from fastapi.responses import Response

from hide.artifact import ArtifactError
from hide.server.errors import ApiError, model_error
from hide.server.models import LoadedAgent, ParsedGrid
from hide.server.pool import Deadline
from hide.server.respond import dumps, encode, finite_list, json_bytes
from hide.server.schemas import ERROR_RESPONSES, ActRequest, ActResponse, ErrorBody, SessionRequest, SessionResponse
from hide.server.sessions import Session, SessionError, SessionRecord, StoredSession
from hide.server.state import ServerState, State

router = APIRouter(tags=["acting"])


def loaded_agent(state: ServerState, ref: str) -> LoadedAgent:
    """The composed agent ``ref`` names; 404/422 in the error shape otherwise."""
    try:
        return state.models.agent(ref)
    except (ArtifactError, OSError) as exc:
        raise model_error(exc, "agent") from exc


def _record(la: LoadedAgent, grid: ParsedGrid, cell_size: float, agent: Any) -> SessionRecord:
    """What a session needs to go on elsewhere: the agent's exact version, the grid, the episode's state."""
    return SessionRecord.new(str(la.resolved.ref), la.resolved.sha256, list(grid.rows), cell_size,
                             agent.episode_state())


def _new_episode(state: ServerState, req: SessionRequest) -> tuple[LoadedAgent, ParsedGrid, Any]:
    la = loaded_agent(state, req.agent)
    la.check_cell_size(req.cell_size)
    grid = state.grids.get(req.grid)
    agent = la.new_agent()
    agent.reset(grid.layout, req.cell_size)
    return la, grid, agent


def _session_answer(la: LoadedAgent, agent: Any, sid: str, expires: float) -> dict[str, Any]:
    return {"session": sid, "expires_in": expires, "agent": la.info, "horizon": agent.horizon,
            "observation_dim": la.observation_dim, "action_dim": la.action_dim}


def _create_session(state: ServerState, req: SessionRequest, owner: str | None, _: Deadline) -> bytes:
    """A session in this process (memory, counted against client ``owner``'s quota) or in the client's token
    (signed: it costs the server nothing, so it is not counted)."""
    la, grid, agent = _new_episode(state, req)
    if state.signed is not None:
        sid = state.signed.issue(_record(la, grid, req.cell_size, agent).model_dump())
        expires = state.signed.ttl_s
    else:
        sess = state.sessions.create(agent, {"loaded": la, "grid": grid, "cell_size": req.cell_size}, owner)
        sid, expires = sess.id, state.sessions.expires_in(sess)
    return encode(_session_answer(la, agent, sid, expires))


def _create_shared(state: ServerState, req: SessionRequest, _: Deadline) -> tuple[dict[str, Any], SessionRecord]:
    """The answer (without its id) and the record of a session for the shared store."""
    assert state.shared is not None
    la, grid, agent = _new_episode(state, req)
    return _session_answer(la, agent, "", state.shared.ttl_s), _record(la, grid, req.cell_size, agent)


@router.post("/v1/sessions", status_code=201, response_model=SessionResponse,
             responses={**ERROR_RESPONSES, 429: {"model": ErrorBody, "description": "too many active sessions"}})
async def create_session(req: SessionRequest, state: State, request: Request) -> Response:
    """Open an episode of a composed agent on a grid; use the id with ``/v1/act``. Each client address holds at
    most ``max_sessions_per_client`` sessions (429 beyond)."""
    owner = request.client.host if request.client is not None else None
    pool = state.pool_for(len(req.grid) * len(req.grid[0]))
    if state.shared is not None:
        answer, record = await pool.run(partial(_create_shared, state, req))
        answer["session"] = await state.shared.create(record, owner)
        return dumps(answer, status=201)
    return json_bytes(await pool.run(partial(_create_session, state, req, owner)), status=201)


@router.delete("/v1/sessions/{session_id}", status_code=204,
               responses={404: {"model": ErrorBody}, 405: {"model": ErrorBody}, 410: {"model": ErrorBody}})
async def delete_session(session_id: str, state: State) -> Response:
    """End a session: its id then answers 410 (on every worker, with a shared store). A signed token cannot be
    revoked — it lives in the client — so deleting one is a 405 saying so, not a 204 while the token keeps
    working."""
    if state.shared is not None:
        await state.shared.delete(session_id)
    elif state.signed is not None:
        state.signed.read(session_id)  # 404/410 for a token that is not (or no longer) valid
        raise ApiError(405, "session_not_revocable", f"this server's sessions are signed tokens (hide serve "
                       f"--workers N without --sessions): the client holds them, so they cannot be revoked; the token "
                       f"stops working {state.signed.ttl_s:g} s after its last use. Discard it, or run the server "
                       "with --sessions redis://HOST:PORT/DB for revocable sessions", "session",
                       headers={"Allow": ""})  # no method may change a signed session
    else:
        state.sessions.delete(session_id)
    return Response(status_code=204)


def _restore(state: ServerState, ref: str, sha256: str, rows: list[str], cell_size: float,
             episode: dict[str, Any]) -> tuple[LoadedAgent, ParsedGrid, float, Any]:
    """The agent of a session kept outside this process (signed token, shared store), its episode restored."""
    la = loaded_agent(state, ref)
    if la.resolved.sha256 != sha256:
        raise SessionError(410, "session_stale", f"{ref} is no longer the version this session ran; "
                           "create a new session")
    grid = state.grids.get(rows)
    agent = la.new_agent()
    agent.reset(grid.layout, cell_size)
    agent.restore_episode(episode)
    return la, grid, float(cell_size), agent


def _act(state: ServerState, req: ActRequest, stored: StoredSession | None,
         _: Deadline) -> tuple[bytes, SessionRecord | None]:
    """One control step: the answer, and with a shared-store session the record of its next state."""
    import torch

    sess: Session | None = None
    lock: contextlib.AbstractContextManager[Any] = contextlib.nullcontext()
    if req.session is not None:
        if req.agent is not None or req.grid is not None:
            raise ApiError(422, "invalid_request", "give either 'session' or 'agent' + 'grid', not both "
                           "(the session already fixes the agent and the grid)", "session")
        if stored is not None:
            rec = stored.record
            la, grid, cell_size, agent = _restore(state, rec.agent, rec.sha256, rec.grid, rec.cell_size,
                                                  rec.episode.model_dump())
        elif state.signed is not None:
            p = state.signed.read(req.session)
            la, grid, cell_size, agent = _restore(state, p["agent"], p["sha256"], p["grid"], p["cell_size"],
                                                  p["episode"])
        else:
            sess = state.sessions.get(req.session)
            la, grid, cell_size, agent = sess.info["loaded"], sess.info["grid"], sess.info["cell_size"], sess.agent
            lock = sess.lock
        if "cell_size" in req.model_fields_set and req.cell_size != cell_size:
            raise ApiError(422, "invalid_request", f"cell_size {req.cell_size:g} differs from the session's "
                           f"{cell_size:g}; open a new session for another maze", "cell_size")
    else:
        if req.agent is None or req.grid is None:
            missing = "agent" if req.agent is None else "grid"
            raise ApiError(422, "invalid_request", f"'{missing}' is required without a 'session' (stateless "
                           "act: agent + grid + cell_size, plans on every call)", missing)
        la = loaded_agent(state, req.agent)
        la.check_cell_size(req.cell_size)
        grid = state.grids.get(req.grid)
        cell_size = req.cell_size
        agent = la.new_agent()
        agent.reset(grid.layout, cell_size)
    if len(req.observation) != la.observation_dim:
        layout = ", ".join(f"{n} ({s})" for n, s in la.observation_fields) or "nothing"
        raise ApiError(422, "invalid_observation", f"observation has {len(req.observation)} values; "
                       f"{la.info['ref']}'s controller expects {la.observation_dim}: {layout}", "observation")
    grid.locate(req.position, cell_size, "position")
    grid.locate(req.goal, cell_size, "goal")
    obs = {"observation": np.asarray(req.observation, dtype=np.float64),
           "achieved_goal": np.asarray(req.position, dtype=np.float64),
           "desired_goal": np.asarray(req.goal, dtype=np.float64)}
    with lock, torch.inference_mode():
        before = len(agent.plans)
        action = agent.act(obs)
        replanned = len(agent.plans) > before
        episode = agent.episode_state()
    out = {"action": finite_list(action, "action", "observation"),
           "subgoal": finite_list(agent.subgoal, "subgoal", "position"),
           "subgoal_relative": finite_list(np.asarray(agent.subgoal) - obs["achieved_goal"], "subgoal", "position"),
           "replanned": bool(replanned), "steps": episode["steps"], "session": None, "expires_in": None}
    record = None
    if sess is not None:
        out.update(session=sess.id, expires_in=state.sessions.expires_in(sess))
    elif stored is not None and state.shared is not None:
        record = _record(la, grid, cell_size, agent)
        out.update(session=stored.id, expires_in=state.shared.ttl_s)
    elif req.session is not None and state.signed is not None:
        out.update(session=state.signed.issue(_record(la, grid, cell_size, agent).model_dump()),
                   expires_in=state.signed.ttl_s)
    return encode(out), record


@router.post("/v1/act", response_model=ActResponse,
             responses={**ERROR_RESPONSES, 410: {"model": ErrorBody, "description": "session gone"}})
async def act(req: ActRequest, state: State) -> Response:
    """The primitive action for one control step (see the module docstring of hide.server.app for sessions)."""
    stored = None
    if req.session is not None and state.shared is not None:
        stored = await state.shared.read(req.session)  # on the loop: the client is asynchronous
    pool = state.pool_for(_act_cells(state, req, stored))
    body, record = await pool.run(partial(_act, state, req, stored))
    if stored is not None and record is not None and state.shared is not None:
        await state.shared.update(stored, record)
    return json_bytes(body)


def _act_cells(state: ServerState, req: ActRequest, stored: StoredSession | None) -> int:
    """The grid size an act works on, to choose its pool (the session is checked here, on the loop: cheap)."""
    rows: list[str] | None = req.grid
    if stored is not None:
        rows = stored.record.grid
    elif req.session is not None:
        rows = state.signed.read(req.session)["grid"] if state.signed is not None else \
            list(state.sessions.get(req.session).info["grid"].rows)
    return len(rows) * len(rows[0]) if rows else 0
