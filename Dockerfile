# One image for every deltaplan service: `python -m services.<name>` picks the service.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app

# Dependencies first (a layer that changes only with pyproject.toml), then the code.
COPY pyproject.toml README.md ./
RUN mkdir -p deltaplan services shared \
    && touch deltaplan/__init__.py services/__init__.py shared/__init__.py \
    && pip install . \
    && pip uninstall -y deltaplan \
    && rm -rf deltaplan services shared build *.egg-info

COPY deltaplan ./deltaplan
COPY services ./services
COPY shared ./shared
RUN pip install --no-deps . && python -c "import shared.bus, services.recorder"

RUN useradd --create-home --uid 10001 deltaplan && mkdir -p /recordings /state \
    && chown deltaplan /recordings /state
USER deltaplan
VOLUME ["/recordings"]

ENV DELTAPLAN_ENDPOINT=tcp/router:7447 \
    DELTAPLAN_RECORDINGS=/recordings

CMD ["python", "-m", "deltaplan", "--help"]
