"""``/metrics``: the process's metrics (``app.metrics``) for Prometheus, never public: an
address in ``KERMITBOT_METRICS_ALLOW`` or a logged-in admin may read them."""

from __future__ import annotations

from ipaddress import ip_address

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import Response

from app.admin.auth import COOKIE, live_session
from app.metrics import CONTENT_TYPE
from app.services import ServicesDep, SessionDep

router = APIRouter()


def allowed_address(request: Request, services: ServicesDep) -> bool:
    host = request.client.host if request.client else None
    if host is None:
        return False
    try:
        address = ip_address(host)
    except ValueError:  # not an address (a test client's name): never on the list
        return False
    return any(address in network for network in services.settings.metrics_networks)


@router.get("/metrics", include_in_schema=False)
def metrics(request: Request, services: ServicesDep, db: SessionDep) -> Response:
    if not allowed_address(request, services) and (
        live_session(db, request.cookies.get(COOKIE, "")) is None
    ):
        services.metrics.refused("metrics-not-allowed")
        raise HTTPException(
            403, "metrics are for the operator: log in, or scrape from an allowed address"
        )
    return Response(services.metrics.exposition(), media_type=CONTENT_TYPE)
