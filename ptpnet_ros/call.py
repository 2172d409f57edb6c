"""``python -m ptpnet_ros.call`` (``ptpnet pick``): one ``/pick_shoe`` or ``/plan_shoe`` call on
a running graph, optionally after ``/sim_camera/reset``; see :mod:`ptpnet_core.cli.pick`.

Exit status: 0 when the answer is a success, 1 when it is a failure (its message says why), 2
when a service is not there within ``--service-wait``, does not answer within ``--timeout``,
or goes away before answering (the graph was stopped).

After a reset it waits, as the ``ptpnet cell`` runner does, until ``sim_arm`` has loaded the
new scene (``/sim_arm/scene_status``, at most ``SCENE_WAIT_S``), so that the simulator's
loading does not share the cores with the pick.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from ptpnet_core.cli.options import MAX_DOMAIN_ID
from ptpnet_core.cli.pick import add_arguments

#: Exit status when the graph did not answer (no service, no answer in time, or gone).
NO_ANSWER = 2
#: How often a waiting call looks whether its server is still there, seconds.
SERVER_CHECK_S = 1.0
#: Consecutive checks without the server after which the call gives up.
SERVER_GONE_CHECKS = 2


def default_domain_id() -> int:
    """``ROS_DOMAIN_ID`` as rclpy reads it (0 when unset or empty).

    :raises ValueError: naming the variable when it is not a domain id."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    if not text.isdigit() or int(text) > MAX_DOMAIN_ID:
        raise ValueError(f"ROS_DOMAIN_ID must be an integer in [0, {MAX_DOMAIN_ID}], got "
                         f"{text!r}")
    return int(text)


def _missing_hint(service: str, domain: int) -> str:
    if service.endswith("/sim_camera/reset"):
        return "is sim_camera running? (a real camera has no reset)"
    return f"is the graph running (ptpnet cell --serve --domain-id {domain})?"


def call_once(client, service: str, args: argparse.Namespace, domain: int) -> tuple[int, dict]:
    """Call ``service`` (a ``std_srvs/Trigger``); (exit status, answer as a dict)."""
    from std_srvs.srv import Trigger

    answer = {"service": service, "domain_id": domain}
    trigger = client.clients.get(service) or client.node.create_client(Trigger, service)
    client.clients[service] = trigger
    if not trigger.wait_for_service(timeout_sec=args.service_wait):
        answer.update(success=False, message=f"no {service} on ROS domain {domain} within "
                      f"{args.service_wait:g} s: {_missing_hint(service, domain)}")
        return NO_ANSWER, answer
    t0 = time.monotonic()
    future = trigger.call_async(Trigger.Request())
    gone, next_check = 0, t0 + SERVER_CHECK_S
    while not future.done():
        now = time.monotonic()
        if now - t0 > args.timeout:
            trigger.remove_pending_request(future)
            answer.update(elapsed_s=now - t0, success=False, message=(
                f"{service} did not answer within {args.timeout:g} s; it may still be "
                f"working, and refuses other calls as busy until it answers"))
            return NO_ANSWER, answer
        if now >= next_check:
            # A server stopped mid-call never answers: do not wait out the whole timeout.
            gone = 0 if trigger.service_is_ready() else gone + 1
            next_check = now + SERVER_CHECK_S
            if gone >= SERVER_GONE_CHECKS:
                trigger.remove_pending_request(future)
                answer.update(elapsed_s=now - t0, success=False, message=(
                    f"{service} went away before answering: was the graph stopped?"))
                return NO_ANSWER, answer
        client.spin_for(0.1)
    response = future.result()
    answer["elapsed_s"] = time.monotonic() - t0
    answer.update(success=bool(response.success), message=response.message)
    return (0 if response.success else 1), answer


def _await_scene(client, reset: dict, args: argparse.Namespace) -> None:
    """After a reset: until ``sim_arm`` has loaded its scene (bounded); notes it in ``reset``."""
    from ptpnet_ros.cell import SCENE_WAIT_S

    try:
        scene = json.loads(reset["message"])
        index = scene["scene_index"]
    except (ValueError, KeyError, TypeError):
        return
    status = client.scene_loaded(index, min(SCENE_WAIT_S, args.timeout))
    reset["scene_loaded"] = None if status is None else status.get("loaded") == "true"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ptpnet pick", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        domain = args.domain_id if args.domain_id is not None else default_domain_id()
    except ValueError as exc:
        parser.error(str(exc))
    from ptpnet_ros.cell import CellClient

    prefix = "" if args.namespace == "/" else args.namespace
    client = CellClient(domain, namespace=prefix)
    answers = []
    status = 0
    try:
        services = ([f"{prefix}/sim_camera/reset"] if args.reset else []) + [
            f"{prefix}/plan_shoe" if args.plan else f"{prefix}/pick_shoe"]
        for service in services:
            status, answer = call_once(client, service, args, domain)
            answers.append(answer)
            if not args.json:
                word = "succeeded" if answer["success"] else "failed"
                print(f"{service} {word}: {answer['message']}",
                      file=sys.stdout if answer["success"] else sys.stderr, flush=True)
            if status:
                break
            if service.endswith("/sim_camera/reset"):
                _await_scene(client, answer, args)
    except KeyboardInterrupt:
        return 130
    finally:
        client.close()
    if args.json:
        result = answers[-1]
        if len(answers) == 2:
            result["reset"] = answers[0]
        print(json.dumps(result, indent=2, ensure_ascii=False))
    return status


if __name__ == "__main__":
    sys.exit(main())
