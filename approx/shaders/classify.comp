// Pre-classification on the GPU: every voxel through the transfer-function table
// (scenes.lookup_table), and the scalar gradient for surface shading. Runs when the volume
// or the transfer function changes, never per frame.
layout(local_size_x = 4, local_size_y = 4, local_size_z = 4) in;

uniform sampler3D u_values;        // normalised scalar grid
uniform vec3 u_voxel_size;         // world units
#ifndef CLASSIFY_POST
layout(IMAGE_FORMAT, binding = 0) writeonly uniform image3D u_eye_out;    // (albedo, extinction)
layout(IMAGE_FORMAT, binding = 1) writeonly uniform image3D u_light_out;  // (indirect, extinction)
#endif
#ifdef SURFACE
layout(IMAGE_FORMAT, binding = 2) writeonly uniform image3D u_surface_out; // (gradient, S)
#endif

float value_at(ivec3 p, ivec3 n) {
    return texelFetch(u_values, clamp(p, ivec3(0), n - 1), 0).r;
}

void main() {
    ivec3 id = ivec3(gl_GlobalInvocationID);
    ivec3 n = textureSize(u_values, 0);
    if (any(greaterThanEqual(id, n))) return;
    float v = value_at(id, n);
    vec4 row0 = table_row(v, 0.25);
    vec4 row1 = table_row(v, 0.75);
#ifndef CLASSIFY_POST
    imageStore(u_eye_out, id, row0);
    imageStore(u_light_out, id, vec4(row1.rgb, row0.a));
#endif
#ifdef SURFACE
    vec3 gradient = vec3(
        value_at(id + ivec3(1, 0, 0), n) - value_at(id - ivec3(1, 0, 0), n),
        value_at(id + ivec3(0, 1, 0), n) - value_at(id - ivec3(0, 1, 0), n),
        value_at(id + ivec3(0, 0, 1), n) - value_at(id - ivec3(0, 0, 1), n)) / (2.0 * u_voxel_size);
    imageStore(u_surface_out, id, vec4(gradient, row1.a));
#endif
}
