# The same steps as the Makefile: a venv with the project installed, headless EGL rendering (Mesa).
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends make libegl1 libgl1 libgles2 libegl-mesa0 \
        libgl1-mesa-dri && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
ENV MUJOCO_GL=egl RETINAV_HOST=0.0.0.0
RUN make venv
EXPOSE 8000 8080
CMD ["make", "run"]
