/* hatn_types.h: the hatn wire contract (hatn-types, layout v4) for C and C++.
 *
 * GENERATED from shared-types/src/abi.rs; do not edit. Regenerate with
 *   HATN_BLESS=1 cargo test -p hatn-types --test abi
 * (the test fails while this file is out of date).
 *
 * hatnd publishes these types over iceoryx2 shared memory; read them in place from the
 * sample, never copy a frame. Service names are "<prefix>/<leaf>" (e.g.
 * "hatn/predictions"). hatnd creates every service: open them, never create them, and
 * leave the QoS settings at their defaults so they match the daemon's. The payload type
 * names below carry the layout version, so iceoryx2 refuses (IncompatibleTypes) a
 * program built against another layout instead of letting it misread memory. In C++ each
 * payload struct has the IOX2_TYPE_NAME iceoryx2 looks for; in C pass the
 * HATN_*_TYPE_NAME string, sizeof and alignof to the payload type details.
 * Counts (len, num_modes, num_insertion) must be clamped to the array sizes on read.
 */
#ifndef HATN_TYPES_H
#define HATN_TYPES_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
#define HATN_STATIC_ASSERT(cond, msg) static_assert(cond, msg)
#define HATN_ALIGNOF(type) alignof(type)
#else
#define HATN_STATIC_ASSERT(cond, msg) _Static_assert(cond, msg)
#define HATN_ALIGNOF(type) _Alignof(type)
#endif

/* Bumped whenever any wire type changes size, order or meaning. */
#define HATN_LAYOUT_VERSION 4u

/* History length the models consume, in steps of DT_S. */
#define HATN_T_H 10

/* Prediction horizon, in steps of DT_S. */
#define HATN_T_F 30

/* Sampling period of perception and of predicted points, seconds. */
#define HATN_DT_S 0.1f

/* Most agents one snapshot or one frame carries. */
#define HATN_MAX_AGENTS 128

/* Most predicted modes per agent. */
#define HATN_MAX_MODES 3

/* Most insertion probabilities per agent. */
#define HATN_MAX_DIA 8

/* Mode.route_id of a map-free (kinematic) mode. */
#define HATN_NO_ROUTE 0xFFFFFFFFu

/* AgentState.kind values. */
#define HATN_KIND_UNKNOWN 0u
#define HATN_KIND_CAR 1u
#define HATN_KIND_TRUCK 2u
#define HATN_KIND_BUS 3u
#define HATN_KIND_MOTORCYCLE 4u
#define HATN_KIND_BICYCLE 5u
#define HATN_KIND_PEDESTRIAN 6u

/* AgentPrediction.status bits. */
#define HATN_STATUS_MODEL 0x00000001u
#define HATN_STATUS_KINEMATIC_FALLBACK 0x00000002u
#define HATN_STATUS_OFF_MAP 0x00000004u
#define HATN_STATUS_NOT_VEHICLE 0x00000008u
#define HATN_STATUS_SHORT_HISTORY 0x00000010u
#define HATN_STATUS_ADAPTED 0x00000020u
#define HATN_STATUS_REJECTED_INVALID 0x00000100u
#define HATN_STATUS_REJECTED_DUPLICATE 0x00000200u
#define HATN_STATUS_ROUTE_INFERRED 0x00000400u
#define HATN_STATUS_TRACK_RESTARTED 0x00000800u

/* Any rejection bit: the entry carries no usable prediction. */
#define HATN_STATUS_REJECTED_ANY 0x00000300u

/* Heartbeat.projection values: how the daemon's map turns lat/lon into the wire's metres (NONE: */
/* no map). */
#define HATN_PROJECTION_NONE 0u
#define HATN_PROJECTION_UTM 1u
#define HATN_PROJECTION_TMERC 2u
#define HATN_PROJECTION_MGRS 3u
#define HATN_PROJECTION_LOCAL 4u

/* PredictionFrame.flags: more agents arrived than fit. */
#define HATN_FRAME_TRUNCATED 0x00000001u

/* Service names, after "<prefix>/". Perception: publish-subscribe of PerceptionSnapshot plus an */
/* event service of the same name; notify it after every publish. */
#define HATN_SERVICE_PERCEPTION "perception"

/* Publish-subscribe of PredictionFrame (history 1: a late subscriber gets the newest frame), */
/* plus an event service of the same name notified after every frame and shortly before it */
/* (event ids FRAME_EVENT_*). */
#define HATN_SERVICE_PREDICTIONS "predictions"

/* Event id on SERVICE_PREDICTIONS: a frame was published. */
#define HATN_FRAME_EVENT_PUBLISHED 0

/* Event id on SERVICE_PREDICTIONS: a frame is about to be published (the daemon is predicting */
/* the tick's last vehicles); stay awake for it to take it at once. */
#define HATN_FRAME_EVENT_SOON 1

/* Publish-subscribe of Heartbeat, about every 100 ms and after every frame. */
#define HATN_SERVICE_HEARTBEAT "heartbeat"

/* Default deployment prefix (hatnd --prefix). */
#define HATN_DEFAULT_PREFIX "hatn"

/* One perceived agent, map frame (metres, m/s, radians). */
typedef struct hatn_AgentState {
    uint32_t track_id;
    uint8_t kind;
    uint8_t _reserved[3];
    float x;
    float y;
    float vx;
    float vy;
    float yaw;
    float length;
    float width;
} hatn_AgentState;
HATN_STATIC_ASSERT(sizeof(hatn_AgentState) == 36, "hatn_AgentState: size differs from hatn-types");
HATN_STATIC_ASSERT(HATN_ALIGNOF(hatn_AgentState) == 4, "hatn_AgentState: alignment differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, track_id) == 0, "hatn_AgentState.track_id: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, kind) == 4, "hatn_AgentState.kind: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, _reserved) == 5, "hatn_AgentState._reserved: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, x) == 8, "hatn_AgentState.x: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, y) == 12, "hatn_AgentState.y: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, vx) == 16, "hatn_AgentState.vx: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, vy) == 20, "hatn_AgentState.vy: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, yaw) == 24, "hatn_AgentState.yaw: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, length) == 28, "hatn_AgentState.length: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentState, width) == 32, "hatn_AgentState.width: offset differs from hatn-types");

/* One perception cycle, written by the perception side (service PERCEPTION). */
typedef struct hatn_PerceptionSnapshot {
#ifdef __cplusplus
    static constexpr const char* IOX2_TYPE_NAME = "hatn.PerceptionSnapshot.v4";
#endif
    uint32_t layout_version;
    uint32_t len;
    uint64_t seq;
    uint64_t stamp_ns;
    hatn_AgentState agents[HATN_MAX_AGENTS];
} hatn_PerceptionSnapshot;
#define HATN_PERCEPTION_SNAPSHOT_TYPE_NAME "hatn.PerceptionSnapshot.v4"
HATN_STATIC_ASSERT(sizeof(hatn_PerceptionSnapshot) == 4632, "hatn_PerceptionSnapshot: size differs from hatn-types");
HATN_STATIC_ASSERT(HATN_ALIGNOF(hatn_PerceptionSnapshot) == 8, "hatn_PerceptionSnapshot: alignment differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PerceptionSnapshot, layout_version) == 0, "hatn_PerceptionSnapshot.layout_version: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PerceptionSnapshot, len) == 4, "hatn_PerceptionSnapshot.len: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PerceptionSnapshot, seq) == 8, "hatn_PerceptionSnapshot.seq: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PerceptionSnapshot, stamp_ns) == 16, "hatn_PerceptionSnapshot.stamp_ns: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PerceptionSnapshot, agents) == 24, "hatn_PerceptionSnapshot.agents: offset differs from hatn-types");

/* One predicted future of one agent, map frame. */
typedef struct hatn_Mode {
    float probability;
    uint32_t route_id;
    float points[HATN_T_F][2];
    float sigma[HATN_T_F];
} hatn_Mode;
HATN_STATIC_ASSERT(sizeof(hatn_Mode) == 368, "hatn_Mode: size differs from hatn-types");
HATN_STATIC_ASSERT(HATN_ALIGNOF(hatn_Mode) == 4, "hatn_Mode: alignment differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Mode, probability) == 0, "hatn_Mode.probability: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Mode, route_id) == 4, "hatn_Mode.route_id: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Mode, points) == 8, "hatn_Mode.points: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Mode, sigma) == 248, "hatn_Mode.sigma: offset differs from hatn-types");

/* The daemon's prediction for one agent. */
typedef struct hatn_AgentPrediction {
#ifdef __cplusplus
    static constexpr const char* IOX2_TYPE_NAME = "hatn.AgentPrediction.v4";
#endif
    uint32_t track_id;
    uint32_t status;
    uint32_t num_modes;
    uint32_t num_insertion;
    float insertion[HATN_MAX_DIA];
    float goal_distance_m;
    uint32_t _reserved;
    uint64_t source_stamp_ns;
    hatn_Mode modes[HATN_MAX_MODES];
} hatn_AgentPrediction;
#define HATN_AGENT_PREDICTION_TYPE_NAME "hatn.AgentPrediction.v4"
HATN_STATIC_ASSERT(sizeof(hatn_AgentPrediction) == 1168, "hatn_AgentPrediction: size differs from hatn-types");
HATN_STATIC_ASSERT(HATN_ALIGNOF(hatn_AgentPrediction) == 8, "hatn_AgentPrediction: alignment differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, track_id) == 0, "hatn_AgentPrediction.track_id: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, status) == 4, "hatn_AgentPrediction.status: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, num_modes) == 8, "hatn_AgentPrediction.num_modes: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, num_insertion) == 12, "hatn_AgentPrediction.num_insertion: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, insertion) == 16, "hatn_AgentPrediction.insertion: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, goal_distance_m) == 48, "hatn_AgentPrediction.goal_distance_m: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, _reserved) == 52, "hatn_AgentPrediction._reserved: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, source_stamp_ns) == 56, "hatn_AgentPrediction.source_stamp_ns: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_AgentPrediction, modes) == 64, "hatn_AgentPrediction.modes: offset differs from hatn-types");

/* All predictions made from one perception snapshot (service PREDICTIONS). */
typedef struct hatn_PredictionFrame {
#ifdef __cplusplus
    static constexpr const char* IOX2_TYPE_NAME = "hatn.PredictionFrame.v4";
#endif
    uint32_t layout_version;
    uint32_t len;
    uint64_t seq;
    uint64_t source_seq;
    uint64_t stamp_ns;
    uint64_t compute_ns;
    uint32_t flags;
    uint32_t rejected_agents;
    uint64_t instance;
    uint64_t published_ns;
    uint64_t input_wait_ns;
    uint64_t map_id;
    hatn_AgentPrediction agents[HATN_MAX_AGENTS];
} hatn_PredictionFrame;
#define HATN_PREDICTION_FRAME_TYPE_NAME "hatn.PredictionFrame.v4"
HATN_STATIC_ASSERT(sizeof(hatn_PredictionFrame) == 149584, "hatn_PredictionFrame: size differs from hatn-types");
HATN_STATIC_ASSERT(HATN_ALIGNOF(hatn_PredictionFrame) == 8, "hatn_PredictionFrame: alignment differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, layout_version) == 0, "hatn_PredictionFrame.layout_version: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, len) == 4, "hatn_PredictionFrame.len: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, seq) == 8, "hatn_PredictionFrame.seq: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, source_seq) == 16, "hatn_PredictionFrame.source_seq: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, stamp_ns) == 24, "hatn_PredictionFrame.stamp_ns: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, compute_ns) == 32, "hatn_PredictionFrame.compute_ns: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, flags) == 40, "hatn_PredictionFrame.flags: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, rejected_agents) == 44, "hatn_PredictionFrame.rejected_agents: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, instance) == 48, "hatn_PredictionFrame.instance: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, published_ns) == 56, "hatn_PredictionFrame.published_ns: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, input_wait_ns) == 64, "hatn_PredictionFrame.input_wait_ns: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, map_id) == 72, "hatn_PredictionFrame.map_id: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_PredictionFrame, agents) == 80, "hatn_PredictionFrame.agents: offset differs from hatn-types");

/* Daemon liveness and counters (service HEARTBEAT). */
typedef struct hatn_Heartbeat {
#ifdef __cplusplus
    static constexpr const char* IOX2_TYPE_NAME = "hatn.Heartbeat.v4";
#endif
    uint32_t layout_version;
    uint32_t pid;
    uint64_t instance;
    uint64_t seq;
    uint64_t stamp_ns;
    uint64_t ticks;
    uint64_t rejected_snapshots;
    uint64_t rejected_agents;
    uint64_t last_source_seq;
    uint64_t skipped_snapshots;
    uint64_t duplicate_snapshots;
    uint32_t tracked_agents;
    uint32_t projection;
    uint64_t map_id;
} hatn_Heartbeat;
#define HATN_HEARTBEAT_TYPE_NAME "hatn.Heartbeat.v4"
HATN_STATIC_ASSERT(sizeof(hatn_Heartbeat) == 96, "hatn_Heartbeat: size differs from hatn-types");
HATN_STATIC_ASSERT(HATN_ALIGNOF(hatn_Heartbeat) == 8, "hatn_Heartbeat: alignment differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, layout_version) == 0, "hatn_Heartbeat.layout_version: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, pid) == 4, "hatn_Heartbeat.pid: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, instance) == 8, "hatn_Heartbeat.instance: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, seq) == 16, "hatn_Heartbeat.seq: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, stamp_ns) == 24, "hatn_Heartbeat.stamp_ns: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, ticks) == 32, "hatn_Heartbeat.ticks: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, rejected_snapshots) == 40, "hatn_Heartbeat.rejected_snapshots: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, rejected_agents) == 48, "hatn_Heartbeat.rejected_agents: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, last_source_seq) == 56, "hatn_Heartbeat.last_source_seq: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, skipped_snapshots) == 64, "hatn_Heartbeat.skipped_snapshots: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, duplicate_snapshots) == 72, "hatn_Heartbeat.duplicate_snapshots: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, tracked_agents) == 80, "hatn_Heartbeat.tracked_agents: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, projection) == 84, "hatn_Heartbeat.projection: offset differs from hatn-types");
HATN_STATIC_ASSERT(offsetof(hatn_Heartbeat, map_id) == 88, "hatn_Heartbeat.map_id: offset differs from hatn-types");

#endif /* HATN_TYPES_H */
