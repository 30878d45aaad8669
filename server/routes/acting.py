"""``/v1/sessions`` and ``/v1/act``: a composed agent acting one control step per call (see server.app).

The agent's work (planning on a replan, the controller's forward pass) runs in the worker pool under
the request's time budget, through the one acting code path (``HierarchicalAgent``).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
from fastapi import APIRouter
from fastapi.responses import Response

from hide_registry.artifact import ArtifactError
from server.errors import ApiError, model_error
from server.models import LoadedAgent
from server.pool import Deadline
from server.respond import dumps, finite_list
from server.schemas import ERROR_RESPONSES, ActRequest, ActResponse, ErrorBody, SessionRequest, SessionResponse
from server.state import ServerState, State

router = APIRouter(tags=["acting"])


def loaded_agent(state: ServerState, ref: str) -> LoadedAgent:
    """The composed agent ``ref`` names; 404/422 in the error shape otherwise."""
    try:
        return state.models.agent(ref)
    except (ArtifactError, OSError) as exc:
        raise model_error(exc, "agent") from exc


def _create_session(state: ServerState, req: SessionRequest, _: Deadline) -> dict[str, Any]:
    la = loaded_agent(state, req.agent)
    la.check_cell_size(req.cell_size)
    grid = state.grids.get(req.grid)
    agent = la.new_agent()
    agent.reset(grid.layout, req.cell_size)
    sess = state.sessions.create(agent, {"loaded": la, "grid": grid, "cell_size": req.cell_size})
    return {"session": sess.id, "expires_in": state.sessions.expires_in(sess), "agent": la.info,
            "horizon": agent.horizon, "observation_dim": la.observation_dim, "action_dim": la.action_dim}


@router.post("/v1/sessions", status_code=201, response_model=SessionResponse,
             responses={**ERROR_RESPONSES, 429: {"model": ErrorBody, "description": "too many active sessions"}})
async def create_session(req: SessionRequest, state: State) -> Response:
    """Open an episode of a composed agent on a grid; use the id with ``/v1/act``."""
    return dumps(await state.pool.run(partial(_create_session, state, req)), status=201)


@router.delete("/v1/sessions/{session_id}", status_code=204,
               responses={404: {"model": ErrorBody}, 410: {"model": ErrorBody}})
async def delete_session(session_id: str, state: State) -> Response:
    """End a session (its id then answers 410)."""
    state.sessions.delete(session_id)
    return Response(status_code=204)


def _act(state: ServerState, req: ActRequest, _: Deadline) -> dict[str, Any]:
    import torch

    sess = None
    if req.session is not None:
        if req.agent is not None or req.grid is not None:
            raise ApiError(422, "invalid_request", "give either 'session' or 'agent' + 'grid', not both "
                           "(the session already fixes the agent and the grid)", "session")
        sess = state.sessions.get(req.session)
        la, grid, cell_size = sess.info["loaded"], sess.info["grid"], sess.info["cell_size"]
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
    if len(req.observation) != la.observation_dim:
        layout = ", ".join(f"{n} ({s})" for n, s in la.observation_fields) or "nothing"
        raise ApiError(422, "invalid_observation", f"observation has {len(req.observation)} values; "
                       f"{la.info['ref']}'s controller expects {la.observation_dim}: {layout}", "observation")
    grid.locate(req.position, cell_size, "position")
    grid.locate(req.goal, cell_size, "goal")
    obs = {"observation": np.asarray(req.observation, dtype=np.float64),
           "achieved_goal": np.asarray(req.position, dtype=np.float64),
           "desired_goal": np.asarray(req.goal, dtype=np.float64)}
    if sess is None:
        agent = la.new_agent()
        agent.reset(grid.layout, cell_size)
        with torch.inference_mode():
            action = agent.act(obs)
        replanned, steps = True, 1
    else:
        agent = sess.agent
        with sess.lock, torch.inference_mode():
            before = len(agent.plans)
            action = agent.act(obs)
            sess.steps += 1
            replanned, steps = len(agent.plans) > before, sess.steps
    sub = np.asarray(agent.subgoal, dtype=np.float64)
    return {"action": finite_list(action, "action", "observation"),
            "subgoal": finite_list(sub, "subgoal", "position"),
            "subgoal_relative": finite_list(sub - obs["achieved_goal"], "subgoal", "position"),
            "replanned": bool(replanned), "steps": steps, "session": None if sess is None else sess.id,
            "expires_in": None if sess is None else state.sessions.expires_in(sess)}


@router.post("/v1/act", response_model=ActResponse,
             responses={**ERROR_RESPONSES, 410: {"model": ErrorBody, "description": "session gone"}})
async def act(req: ActRequest, state: State) -> Response:
    """The primitive action for one control step (see the module docstring of server.app for sessions)."""
    return dumps(await state.pool.run(partial(_act, state, req)))
