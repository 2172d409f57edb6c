"""``python -m ptpnet_ros.call`` (``ptpnet pick``): one ``/pick_shoe`` or ``/plan_shoe`` call on
a running graph, optionally after ``/sim_camera/reset``; see :mod:`ptpnet_core.cli.pick`.

Exit status: 0 when the answer is a success, 1 when it is a failure (its message says why), 2
when a service is not there within ``--service-wait`` or does not answer within ``--timeout``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from ptpnet_core.cli.options import MAX_DOMAIN_ID
from ptpnet_core.cli.pick import add_arguments

#: Exit status when the graph did not answer (no service, or no answer in time).
NO_ANSWER = 2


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


def call_once(client, service: str, args: argparse.Namespace, domain: int) -> tuple[int, dict]:
    """Call ``service`` (a ``std_srvs/Trigger``); (exit status, answer as a dict)."""
    from std_srvs.srv import Trigger

    answer = {"service": service, "domain_id": domain}
    trigger = client.clients.get(service) or client.node.create_client(Trigger, service)
    client.clients[service] = trigger
    if not trigger.wait_for_service(timeout_sec=args.service_wait):
        answer.update(success=False, message=f"no {service} on ROS domain {domain} within "
                      f"{args.service_wait:g} s: is the graph running (ptpnet cell --serve "
                      f"--domain-id {domain})?")
        return NO_ANSWER, answer
    t0 = time.monotonic()
    response = client.call(service, args.timeout)
    answer["elapsed_s"] = time.monotonic() - t0
    if response is None:
        answer.update(success=False,
                      message=f"{service} did not answer within {args.timeout:g} s")
        return NO_ANSWER, answer
    answer.update(success=bool(response.success), message=response.message)
    return (0 if response.success else 1), answer


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ptpnet_ros.call",
                                     description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        domain = args.domain_id if args.domain_id is not None else default_domain_id()
    except ValueError as exc:
        parser.error(str(exc))
    from ptpnet_ros.cell import CellClient

    client = CellClient(domain)
    answers = []
    try:
        services = (["/sim_camera/reset"] if args.reset else []) + [
            "/plan_shoe" if args.plan else "/pick_shoe"]
        status = 0
        for service in services:
            status, answer = call_once(client, service, args, domain)
            answers.append(answer)
            if not args.json:
                word = "succeeded" if answer["success"] else "failed"
                print(f"{service} {word}: {answer['message']}",
                      file=sys.stdout if answer["success"] else sys.stderr)
            if status:
                break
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
