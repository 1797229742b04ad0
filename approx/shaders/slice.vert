// Proxy slice polygons (box-plane intersections), drawn from the eye or from the light.
in vec3 in_position;      // world space, on the current slice plane
uniform mat4 u_mvp;       // world -> clip of the buffer being drawn
out vec3 v_world;

void main() {
    v_world = in_position;
    gl_Position = u_mvp * vec4(in_position, 1.0);
}
