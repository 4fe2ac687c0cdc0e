# The study server. Build: docker build -t kermitbot .
# Run:   docker run -p 8000:8000 -v kermitbot-data:/data kermitbot
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    KERMITBOT_HOST=0.0.0.0 \
    KERMITBOT_PORT=8000 \
    KERMITBOT_DATABASE_URL=sqlite:////data/kermitbot.db \
    NUMBA_CACHE_DIR=/tmp/numba

WORKDIR /srv/kermitbot
COPY pyproject.toml constraints.txt README.md alembic.ini ./
COPY agent ./agent
COPY app ./app
COPY analysis ./analysis
COPY kermitbot ./kermitbot
COPY migrations ./migrations
COPY templates ./templates
COPY static ./static
COPY locale ./locale
RUN pip install --no-cache-dir -c constraints.txt -e . && mkdir -p /data && useradd --system kermitbot && chown kermitbot /data
USER kermitbot
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"
CMD ["kermitbot", "serve"]
