/*
 * A C client of nbf: parses a blob, encodes a light, shades every vertex and writes
 * the radiance as raw little-endian floats (3 per vertex).
 *
 *   client BLOB ENV OUT
 *
 * BLOB: an .nbf file. ENV: N*N*3 raw floats, the octahedral environment the model
 * expects. OUT: written. Exit status 0 when every call behaved as documented.
 * Encoding and shading run again on a thread with a 32 KB stack, as engines' worker
 * threads have, and must give the same bytes (parsing needs more: runtime/README.md).
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nbf.h"

static void *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    void *data = malloc(size > 0 ? (size_t)size : 1); /* malloc: aligned for any type */
    if (data && fread(data, 1, (size_t)size, f) != (size_t)size) {
        free(data);
        data = NULL;
    }
    fclose(f);
    *len = (size_t)size;
    return data;
}

#define CHECK(call)                                                                 \
    do {                                                                            \
        NbfStatus status_ = (call);                                                 \
        if (status_ != NBF_STATUS_OK) {                                             \
            fprintf(stderr, "%s failed: %s\n", #call, nbf_status_message(status_)); \
            return 1;                                                               \
        }                                                                           \
    } while (0)

/* Parses, encodes and shades on a small stack: what a worker thread of an engine does. */
typedef struct {
    const unsigned char *blob;
    size_t blob_len;
    const float *env;
    uint32_t texels, vertices;
    float *radiance;
    int failed;
} SmallStackJob;

static void *small_stack_job(void *arg) {
    SmallStackJob *job = arg;
    const float albedo[3] = {0.8f, 0.8f, 0.8f};
    NbfModel *model = NULL;
    NbfLight *first = NULL, *light = NULL;
    NbfScratch *scratch = NULL;
    /* Two lights from one scratch (the second reuses what the first left in it), then
       shading with it: the same bytes as the main thread's. */
    job->failed = nbf_model_parse(job->blob, job->blob_len, &model) != NBF_STATUS_OK ||
                  nbf_scratch_new(&scratch, NULL) != NBF_STATUS_OK ||
                  nbf_light_encode_with_scratch(model, job->env, job->texels, scratch, &first) != NBF_STATUS_OK ||
                  nbf_light_encode_with_scratch(model, job->env, job->texels, scratch, &light) != NBF_STATUS_OK ||
                  nbf_shade_with_scratch(model, light, scratch, 0, job->vertices, albedo, job->radiance) !=
                      NBF_STATUS_OK ||
                  nbf_shade(model, first, 0, job->vertices, albedo, job->radiance) != NBF_STATUS_OK;
    nbf_scratch_free(scratch);
    nbf_light_free(first);
    nbf_light_free(light);
    nbf_model_free(model);
    return NULL;
}

#define EXPECT(call, expected)                                                         \
    do {                                                                               \
        NbfStatus status_ = (call);                                                    \
        if (status_ != (expected)) {                                                   \
            fprintf(stderr, "%s returned %d, expected %d\n", #call, status_, expected); \
            return 1;                                                                  \
        }                                                                              \
    } while (0)

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s BLOB ENV OUT\n", argv[0]);
        return 2;
    }
    size_t blob_len = 0, env_len = 0;
    unsigned char *blob = read_file(argv[1], &blob_len);
    float *env = read_file(argv[2], &env_len);
    if (!blob || !env) {
        fprintf(stderr, "cannot read the inputs\n");
        return 1;
    }
    printf("nbf C API version %u\n", nbf_abi_version());

    char message[256];
    CHECK(nbf_blob_check(blob, blob_len, message, sizeof message));
    /* A corrupted copy is rejected with a reason. */
    unsigned char *bad = malloc(blob_len);
    memcpy(bad, blob, blob_len);
    bad[blob_len - 1] ^= 0x5a;
    EXPECT(nbf_blob_check(bad, blob_len, message, sizeof message), NBF_STATUS_INVALID_BLOB);
    printf("corrupted blob: %s\n", message);
    /* On failure the out pointer is NULL, so the usual cleanup path is safe. */
    NbfModel *rejected = (NbfModel *)bad;
    EXPECT(nbf_model_parse(bad, blob_len, &rejected), NBF_STATUS_INVALID_BLOB);
    EXPECT(nbf_model_parse(NULL, blob_len, &rejected), NBF_STATUS_NULL_POINTER);
    if (rejected != NULL) {
        fprintf(stderr, "nbf_model_parse left *out_model set on failure\n");
        return 1;
    }
    nbf_model_free(rejected);
    free(bad);
    message[0] = 0;
    EXPECT(nbf_blob_check(NULL, 0, message, sizeof message), NBF_STATUS_NULL_POINTER);
    if (message[0] == 0) {
        fprintf(stderr, "nbf_blob_check(NULL) wrote no message\n");
        return 1;
    }

    NbfModel *model = NULL;
    CHECK(nbf_model_parse(blob, blob_len, &model));
    NbfModelInfo info;
    CHECK(nbf_model_info(model, &info));
    printf("model: %u vertices, %ux%u octahedral map, D = %u, %s\n", info.vertex_count, info.resolution,
           info.resolution, info.latent_dim, info.shared ? "shared" : "separate");
    if (env_len != (size_t)info.texel_count * 3 * sizeof(float)) {
        fprintf(stderr, "ENV holds %zu bytes, the model needs %u texels\n", env_len, info.texel_count);
        return 1;
    }

    NbfLight *light = NULL;
    EXPECT(nbf_light_encode(model, env, info.texel_count - 1, &light), NBF_STATUS_WRONG_LENGTH);
    CHECK(nbf_light_encode(model, env, info.texel_count, &light));
    float energy[3];
    CHECK(nbf_light_energy(light, energy));
    printf("energy: %g %g %g\n", energy[0], energy[1], energy[2]);

    const float albedo[3] = {0.8f, 0.8f, 0.8f};
    float *radiance = malloc((size_t)info.vertex_count * 3 * sizeof(float));
    EXPECT(nbf_shade(model, light, 1, info.vertex_count, albedo, radiance), NBF_STATUS_VERTEX_RANGE);
    CHECK(nbf_shade(model, light, 0, info.vertex_count, albedo, radiance));

    /* The same on a 32 KB stack. */
    float *again = malloc((size_t)info.vertex_count * 3 * sizeof(float));
    SmallStackJob job = {blob, blob_len, env, info.texel_count, info.vertex_count, again, 1};
    pthread_attr_t attr;
    pthread_t thread;
    if (pthread_attr_init(&attr) != 0 || pthread_attr_setstacksize(&attr, 32 * 1024) != 0 ||
        pthread_create(&thread, &attr, small_stack_job, &job) != 0 || pthread_join(thread, NULL) != 0) {
        fprintf(stderr, "cannot run a thread with a 32 KB stack\n");
        return 1;
    }
    pthread_attr_destroy(&attr);
    if (job.failed || memcmp(again, radiance, (size_t)info.vertex_count * 3 * sizeof(float)) != 0) {
        fprintf(stderr, "shading on a 32 KB stack failed or differs\n");
        return 1;
    }
    free(again);
    printf("the same on a 32 KB stack\n");

    /* Time of day: a sky evaluated into the model's map, then lit like any map. */
    float *sky = malloc((size_t)info.texel_count * 3 * sizeof(float));
    EXPECT(nbf_sky_octahedral(95.0f, 0.0f, 3.0f, 0.2f, info.resolution, sky, info.texel_count),
           NBF_STATUS_OUT_OF_RANGE);
    EXPECT(nbf_sky_octahedral(20.0f, 90.0f, 3.0f, 0.2f, info.resolution, sky, info.texel_count - 1),
           NBF_STATUS_WRONG_LENGTH);
    CHECK(nbf_sky_octahedral(20.0f, 90.0f, 3.0f, 0.2f, info.resolution, sky, info.texel_count));
    NbfLight *sun = NULL;
    CHECK(nbf_light_encode(model, sky, info.texel_count, &sun));
    float *under_sky = malloc((size_t)info.vertex_count * 3 * sizeof(float));
    CHECK(nbf_shade(model, sun, 0, info.vertex_count, albedo, under_sky));
    CHECK(nbf_light_energy(sun, energy));
    if (!(energy[0] > 0.0f && energy[1] > 0.0f && energy[2] > 0.0f)) {
        fprintf(stderr, "the sky has no energy: %g %g %g\n", energy[0], energy[1], energy[2]);
        return 1;
    }
    printf("a sky at 20 degrees: energy %g %g %g\n", energy[0], energy[1], energy[2]);
    nbf_light_free(sun);
    free(under_sky);
    free(sky);

    /* A map turned every frame: prepared once, then resampled each time. */
    const uint32_t map_w = 256, map_h = 128;
    float *map = malloc((size_t)map_w * map_h * 3 * sizeof(float));
    for (uint32_t i = 0; i < map_w * map_h; i++) {
        float up = 1.0f - 2.0f * ((float)(i / map_w) + 0.5f) / (float)map_h;
        map[3 * i] = 1.0f + 0.5f * up;
        map[3 * i + 1] = 1.0f;
        map[3 * i + 2] = 0.5f + 0.25f * up * up;
    }
    size_t storage_len = nbf_prepared_equirect_len(map_w, map_h, info.resolution);
    float *storage = malloc(storage_len * sizeof(float));
    EXPECT(nbf_prepare_equirect(map, map_w, map_h, info.resolution, storage, storage_len - 1),
           NBF_STATUS_WRONG_LENGTH);
    CHECK(nbf_prepare_equirect(map, map_w, map_h, info.resolution, storage, storage_len));
    const float turn[4] = {0.0f, 0.38268343f, 0.0f, 0.92387953f}; /* 45 degrees about +Y */
    float *turned = malloc((size_t)info.texel_count * 3 * sizeof(float));
    float *exact = malloc((size_t)info.texel_count * 3 * sizeof(float));
    CHECK(nbf_resample_prepared(storage, storage_len, turn, turned, info.texel_count));
    CHECK(nbf_resample_equirect(map, map_w, map_h, turn, info.resolution, exact, info.texel_count));
    double distance = 0.0;
    for (uint32_t i = 0; i < info.texel_count * 3; i++) {
        distance += (turned[i] - exact[i]) * (turned[i] - exact[i]) / (exact[i] * exact[i]);
    }
    distance = sqrt(distance / (info.texel_count * 3.0));
    if (!(distance < 0.05)) {
        fprintf(stderr, "the prepared map is %g (RMS, relative) from the exact one\n", distance);
        return 1;
    }
    /* A cubemap the same way: a constant one stays about constant (aliasing aside). */
    const uint32_t face = 32;
    float *cube = malloc((size_t)6 * face * face * 3 * sizeof(float));
    for (uint32_t i = 0; i < 6 * face * face * 3; i++) cube[i] = 1.0f;
    size_t cube_len = nbf_prepared_cubemap_len(face, info.resolution);
    float *cube_storage = malloc(cube_len * sizeof(float));
    if (nbf_prepared_cubemap_len(0, info.resolution) != 0 || cube_len == 0) {
        fprintf(stderr, "nbf_prepared_cubemap_len is wrong\n");
        return 1;
    }
    CHECK(nbf_prepare_cubemap(cube, face, info.resolution, cube_storage, cube_len));
    CHECK(nbf_resample_prepared(cube_storage, cube_len, NULL, exact, info.texel_count));
    for (uint32_t i = 0; i < info.texel_count * 3; i++) {
        if (!(exact[i] > 0.7f && exact[i] < 1.3f)) {
            fprintf(stderr, "a constant cubemap turned to %g at %u\n", exact[i], i);
            return 1;
        }
    }
    free(cube_storage);
    free(cube);
    NbfLight *turned_light = NULL;
    CHECK(nbf_light_encode(model, turned, info.texel_count, &turned_light));
    printf("a prepared map turned: %.4f (RMS, relative) from the exact resampling\n", distance);
    nbf_light_free(turned_light);
    free(exact);
    free(turned);
    free(storage);
    free(map);

    FILE *out = fopen(argv[3], "wb");
    if (!out || fwrite(radiance, sizeof(float), (size_t)info.vertex_count * 3, out) != (size_t)info.vertex_count * 3) {
        fprintf(stderr, "cannot write %s\n", argv[3]);
        return 1;
    }
    fclose(out);
    printf("shaded %u vertices\n", info.vertex_count);

    nbf_light_free(light);
    nbf_model_free(model);
    free(radiance);
    free(env);
    free(blob);
    return 0;
}
