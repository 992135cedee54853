/* A minimal Embree 3 occlusion shim for trainer/benches/rays.rs (feature "embree"):
 * one static triangle scene, occlusion queries on the calling thread: single rays, or
 * coherent streams. */
#include <embree3/rtcore.h>
#include <math.h>
#include <stddef.h>

typedef struct {
    RTCDevice device;
    RTCScene scene;
} NbfEmbree;

static NbfEmbree g_embree;

int nbf_embree_build(const float *positions, size_t vertex_count, const unsigned *triangles, size_t triangle_count) {
    g_embree.device = rtcNewDevice("threads=1");
    if (!g_embree.device) return 0;
    g_embree.scene = rtcNewScene(g_embree.device);
    rtcSetSceneBuildQuality(g_embree.scene, RTC_BUILD_QUALITY_HIGH);
    RTCGeometry geometry = rtcNewGeometry(g_embree.device, RTC_GEOMETRY_TYPE_TRIANGLE);
    float *v = rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), vertex_count);
    unsigned *t = rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), triangle_count);
    for (size_t i = 0; i < 3 * vertex_count; i++) v[i] = positions[i];
    for (size_t i = 0; i < 3 * triangle_count; i++) t[i] = triangles[i];
    rtcCommitGeometry(geometry);
    rtcAttachGeometry(g_embree.scene, geometry);
    rtcReleaseGeometry(geometry);
    rtcCommitScene(g_embree.scene);
    return 1;
}

/* For each ray (origin, direction: 3 floats each), out[i] = 1 when unoccluded. */
void nbf_embree_occluded(const float *origins, const float *directions, size_t count, unsigned char *out) {
    struct RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    for (size_t i = 0; i < count; i++) {
        struct RTCRay ray;
        ray.org_x = origins[3 * i];
        ray.org_y = origins[3 * i + 1];
        ray.org_z = origins[3 * i + 2];
        ray.dir_x = directions[3 * i];
        ray.dir_y = directions[3 * i + 1];
        ray.dir_z = directions[3 * i + 2];
        ray.tnear = 0.0f;
        ray.tfar = INFINITY;
        ray.mask = 0xFFFFFFFF;
        ray.flags = 0;
        ray.time = 0.0f;
        rtcOccluded1(g_embree.scene, &context, &ray);
        out[i] = ray.tfar >= 0.0f; /* Embree sets tfar to -inf on a hit */
    }
}

/* The same, one rtcOccluded1M stream per group of rays (a vertex's rays, which share
 * their origin), with the coherent flag: Embree's best single-thread mode for such rays.
 * Group g is rays starts[g] .. starts[g + 1]. */
void nbf_embree_occluded_streams(const float *origins, const float *directions, const size_t *starts, size_t groups,
                                 unsigned char *out) {
    enum { CAPACITY = 4096 };
    static struct RTCRay rays[CAPACITY];
    struct RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    for (size_t g = 0; g < groups; g++) {
        for (size_t first = starts[g]; first < starts[g + 1]; first += CAPACITY) {
            size_t count = starts[g + 1] - first;
            if (count > CAPACITY) count = CAPACITY;
            for (size_t k = 0; k < count; k++) {
                size_t i = first + k;
                struct RTCRay *ray = &rays[k];
                ray->org_x = origins[3 * i];
                ray->org_y = origins[3 * i + 1];
                ray->org_z = origins[3 * i + 2];
                ray->dir_x = directions[3 * i];
                ray->dir_y = directions[3 * i + 1];
                ray->dir_z = directions[3 * i + 2];
                ray->tnear = 0.0f;
                ray->tfar = INFINITY;
                ray->mask = 0xFFFFFFFF;
                ray->flags = 0;
                ray->time = 0.0f;
            }
            rtcOccluded1M(g_embree.scene, &context, rays, (unsigned)count, sizeof(struct RTCRay));
            for (size_t k = 0; k < count; k++) out[first + k] = rays[k].tfar >= 0.0f;
        }
    }
}

void nbf_embree_release(void) {
    rtcReleaseScene(g_embree.scene);
    rtcReleaseDevice(g_embree.device);
}
