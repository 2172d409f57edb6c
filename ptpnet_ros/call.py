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
import sys
import time

from ptpnet_core.cli.pick import add_arguments
from ptpnet_ros.cell import CellClient, default_domain_id

#: Exit status when the graph did not answer (no service, no answer in time, or gone).
NO_ANSWER = 2


def _missing_hint(service: str, domain: int) -> str:
    if service.endswith("/sim_camera/reset"):
        return "is sim_camera running? (a real camera has no reset)"
    return f"is the graph running (ptpnet cell --serve --domain-id {domain})?"


def call_once(client, service: str, args: argparse.Namespace, domain: int) -> tuple[int, dict]:
    """Call ``service`` (a ``std_srvs/Trigger``); (exit status, answer as a dict)."""
    answer = {"service": service, "domain_id": domain}
    t0 = time.monotonic()
    response, why = client.call_trigger(service, args.timeout, service_wait_s=args.service_wait)
    if why == "no_service":
        answer.update(success=False, message=f"no {service} on ROS domain {domain} within "
                      f"{args.service_wait:g} s: {_missing_hint(service, domain)}")
        return NO_ANSWER, answer
    answer["elapsed_s"] = time.monotonic() - t0
    if response is None:
        answer.update(success=False, message=(
            f"{service} did not answer within {args.timeout:g} s; it may still be working, "
            f"and refuses other calls as busy until it answers" if why == "timeout" else
            f"{service} went away before answering: was the graph stopped?"))
        return NO_ANSWER, answer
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
