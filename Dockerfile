# CPU image of the easnet-search HTTP service: `docker build -t easnet-search . && docker run -p 8000:8000 easnet-search`
# State (sub-network cache, uploaded latency tables) lives in /data; mount a volume there to keep it.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /src
COPY . /src
# the README's install; the extra index makes pip pick torch's CPU build (the constraints pin its version)
RUN pip install -c constraints.txt --extra-index-url https://download.pytorch.org/whl/cpu . \
    && rm -rf /src

RUN useradd --create-home --uid 10001 easnet && mkdir -p /data && chown easnet:easnet /data
USER easnet
WORKDIR /home/easnet
ENV EASNET_DATA_DIR=/data
VOLUME ["/data"]

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]
CMD ["easnet", "serve", "--host", "0.0.0.0", "--port", "8000"]
