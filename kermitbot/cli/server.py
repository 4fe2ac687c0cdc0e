"""``kermitbot serve`` (the study server) and ``kermitbot demo`` (the agent in a terminal)."""

from __future__ import annotations

import argparse
import logging
import logging.config
from typing import Any

from agent.config import ALGORITHMS, LearnerConfig
from agent.gridworld import ACTIONS, TaskSpec, make_task, optimal_actions
from agent.learner import Learner
from agent.timing import seconds_to_next_step
from kermitbot.cli.common import add_db


def serve(args: argparse.Namespace) -> int:
    """Run the study server (SQLite by default, with a ready demo study)."""
    import uvicorn
    from uvicorn.config import LOGGING_CONFIG

    from app.leases import seat_of
    from app.log_format import json_logging
    from app.main import create_app, prepare_database
    from app.settings import Settings

    overrides = {
        k: v
        for k, v in {"host": args.host, "port": args.port, "database_url": args.db}.items()
        if v
    }
    settings = Settings(**overrides)
    log_config: dict[str, Any] | None = None
    if settings.log_format == "json":
        log_config = json_logging(args.log_level)
        logging.config.dictConfig(log_config)
    else:  # the app's own loggers (uvicorn configures only its own), at the same level
        logging.basicConfig(
            level=args.log_level.upper(), format="%(levelname)s: %(name)s: %(message)s"
        )
    db = prepare_database(settings)
    db.dispose()
    # where to reach the server and the first admin's password: printed, or logged as JSON
    say = logging.getLogger("kermitbot.serve").warning if log_config else print
    say(f"Kermitbot study server on {settings.base_url}")
    say(f"Admin: {settings.base_url}/admin")
    if settings.local_links_notice:
        say(settings.local_links_notice)
    for notice in db.notices:
        say(notice)
    say(
        f"Demo study participant link: {settings.base_url}/study/demo?PROLIFIC_PID=demo-participant"
    )
    say(f"(or without a platform id: {settings.base_url}/study/demo)")
    uvicorn.run(
        create_app(settings, server_process=True, seat=seat_of(settings.host, settings.port)),
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        log_config=log_config or LOGGING_CONFIG,
        # messages are a few hundred bytes: compressing each costs more CPU than it saves
        ws_per_message_deflate=False,
        # a frame larger than the protocol allows is refused as it is read, never buffered
        ws_max_size=settings.max_frame_bytes,
    )
    return 0


def demo(args: argparse.Namespace) -> int:
    """Train VI-TAMER on Loop-Maze with a scripted trainer on a virtual clock."""
    task = make_task(TaskSpec(episodic=args.episodic))
    learner = Learner(task, LearnerConfig(algorithm=args.algorithm, gamma=args.gamma), args.seed)
    good = optimal_actions(task)
    state, now, goals = task.start, 0.0, 0
    for step in range(args.steps):
        decision = learner.act(state, now)
        learner.step_shown(step, now)
        value = 1.0 if decision.action in good[state] else -1.0
        # 0.6 s after the move is drawn: with the 0.15–0.40 s delay, all credit is this move's
        learner.press(step, value, now + 0.6, step)
        reached = int(task.env_next[state, decision.action]) == task.goal
        goals += reached
        if reached or step % 50 == 0:
            print(f"step {step:3}  {ACTIONS[decision.action]:5}  goals {goals}")
        state = task.position_after(state, decision.action)
        now += seconds_to_next_step(reached)
    learner.finish(now)
    print(f"{goals} goals in {args.steps} steps; Ĥ updates {learner.reward_updates}")
    return 0


def register(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = commands.add_parser("serve", help=serve.__doc__)
    p.add_argument("--host", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default 8000)")
    add_db(p)
    p.add_argument("--log-level", default="info")
    p.set_defaults(run=serve)
    p = commands.add_parser("demo", help=demo.__doc__)
    p.add_argument("--algorithm", choices=ALGORITHMS, default="vi")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--episodic", action="store_true")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=demo)
