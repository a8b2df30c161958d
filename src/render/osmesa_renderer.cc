// OpenGL rasterization in an OSMesa (llvmpipe) context: no display, no GPU. Colours are kept
// in BGR order throughout so that the readback is an OpenCV image. Depth is written as the
// camera z of each fragment into a float attachment (exact, unlike the depth buffer).
#define GL_GLEXT_PROTOTYPES
#include <GL/osmesa.h>
#include <GL/gl.h>
#include <GL/glext.h>

#include <array>
#include <cmath>
#include <mutex>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "facemvs/core/error.h"
#include "facemvs/render/renderer.h"
#include "scene.h"

namespace facemvs {
namespace {

const char* kVertexShader = R"(#version 330 core
layout(location = 0) in vec3 a_position;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec2 a_uv;
layout(location = 3) in vec3 a_color;
uniform mat4 u_cam_from_world;
uniform mat4 u_projection;
out vec3 v_world;
out vec3 v_normal;
out vec2 v_uv;
out vec3 v_color;
out float v_z;
void main() {
  vec4 p_cam = u_cam_from_world * vec4(a_position, 1.0);
  v_world = a_position;
  v_normal = a_normal;
  v_uv = a_uv;
  v_color = a_color;
  v_z = p_cam.z;
  gl_Position = u_projection * p_cam;
}
)";

const char* kFragmentShader = R"(#version 330 core
in vec3 v_world;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_color;
in float v_z;
uniform sampler2D u_texture;
uniform int u_use_texture;
uniform int u_unlit;
uniform vec3 u_light;
uniform vec3 u_camera_center;
uniform float u_ambient;
uniform float u_diffuse;
layout(location = 0) out vec4 o_color;
layout(location = 1) out float o_z;
void main() {
  vec3 albedo = u_use_texture == 1 ? texture(u_texture, v_uv).rgb : v_color;
  vec3 n = normalize(v_normal);
  if (dot(n, v_world - u_camera_center) > 0.0) n = -n;
  float shade = u_unlit == 1 ? 1.0 : u_ambient + u_diffuse * max(0.0, dot(n, u_light));
  o_color = vec4(albedo * shade, 1.0);
  o_z = v_z;
}
)";

GLuint CompileShader(GLenum type, const char* source) {
  GLuint shader = glCreateShader(type);
  glShaderSource(shader, 1, &source, nullptr);
  glCompileShader(shader);
  GLint ok = 0;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048];
    glGetShaderInfoLog(shader, sizeof(log), nullptr, log);
    ThrowError("OSMesa could not compile a shader: ", log);
  }
  return shader;
}

// OSMesa contexts are not to be used from two threads at once.
std::mutex& GlMutex() {
  static std::mutex mutex;
  return mutex;
}

class OSMesaRenderer : public Renderer {
 public:
  OSMesaRenderer(const TriangleMesh& mesh, const RenderOptions& options)
      : options_(options), scene_(render_internal::PrepareScene(mesh, options)) {
    std::lock_guard<std::mutex> lock(GlMutex());
    const int attribs[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 24,
                           OSMESA_PROFILE, OSMESA_CORE_PROFILE,
                           OSMESA_CONTEXT_MAJOR_VERSION, 3, OSMESA_CONTEXT_MINOR_VERSION, 3, 0};
    context_ = OSMesaCreateContextAttribs(attribs, nullptr);
    if (!context_) ThrowError("OSMesa could not create an OpenGL 3.3 context.");
    MakeCurrent();
    Upload();
  }

  ~OSMesaRenderer() override {
    std::lock_guard<std::mutex> lock(GlMutex());
    MakeCurrent();
    glDeleteBuffers(1, &vbo_);
    glDeleteVertexArrays(1, &vao_);
    if (texture_) glDeleteTextures(1, &texture_);
    glDeleteProgram(program_);
    OSMesaDestroyContext(context_);
  }

  RenderResult Render(const Camera& camera, const Rigid3d& cam_from_world) override {
    camera.Check();
    if (!camera.HasDistortion()) return RenderPinhole(camera, cam_from_world);
    // Render a pinhole view that covers the distorted image, then resample it.
    const int s = options_.distortion_supersample;
    double xmin = 1e9, xmax = -1e9, ymin = 1e9, ymax = -1e9;
    const auto extend = [&](double px, double py) {
      const Eigen::Vector2d n = camera.CamFromImg({px, py});
      xmin = std::min(xmin, n.x()), xmax = std::max(xmax, n.x());
      ymin = std::min(ymin, n.y()), ymax = std::max(ymax, n.y());
    };
    for (int x = 0; x <= camera.width; x += 4) extend(x, 0), extend(x, camera.height);
    for (int y = 0; y <= camera.height; y += 4) extend(0, y), extend(camera.width, y);
    const Intrinsics k = camera.GetIntrinsics();
    Intrinsics big;
    big.fx = s * k.fx, big.fy = s * k.fy;
    big.cx = -xmin * big.fx + 2, big.cy = -ymin * big.fy + 2;
    const int w = static_cast<int>(std::ceil((xmax - xmin) * big.fx)) + 4;
    const int h = static_cast<int>(std::ceil((ymax - ymin) * big.fy)) + 4;
    if (w > 16384 || h > 16384) ThrowError("The camera's distortion is too strong to render.");
    const Camera pinhole = Camera::Create(CameraModel::kPinhole, w, h, big);
    const RenderResult hi = RenderPinhole(pinhole, cam_from_world);

    cv::Mat map(camera.height, camera.width, CV_32FC2);
    const std::vector<Eigen::Vector2d>& rays = ray_cache_.Get(camera);
    for (int y = 0; y < camera.height; ++y) {
      for (int x = 0; x < camera.width; ++x) {
        const Eigen::Vector2d& n = rays[static_cast<size_t>(y) * camera.width + x];
        // OpenCV's remap puts pixel centres at integers.
        map.at<cv::Vec2f>(y, x) = cv::Vec2f(static_cast<float>(big.fx * n.x() + big.cx - 0.5),
                                            static_cast<float>(big.fy * n.y() + big.cy - 0.5));
      }
    }
    RenderResult out;
    cv::remap(hi.color, out.color, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    cv::remap(hi.mask, out.mask, map, cv::noArray(), cv::INTER_NEAREST, cv::BORDER_CONSTANT);
    // Inverse depth is affine in image coordinates over a plane: interpolate it where all four
    // neighbours are covered, else take the nearest sample.
    cv::Mat inverse_depth, coverage, nearest_depth, interpolated_inverse, interpolated_coverage;
    cv::divide(1.0, hi.depth, inverse_depth);
    inverse_depth.setTo(0, hi.mask == 0);
    hi.mask.convertTo(coverage, CV_32F, 1.0 / 255);
    cv::remap(inverse_depth, interpolated_inverse, map, cv::noArray(), cv::INTER_LINEAR,
              cv::BORDER_CONSTANT);
    cv::remap(coverage, interpolated_coverage, map, cv::noArray(), cv::INTER_LINEAR,
              cv::BORDER_CONSTANT);
    cv::remap(hi.depth, nearest_depth, map, cv::noArray(), cv::INTER_NEAREST,
              cv::BORDER_CONSTANT);
    out.depth = nearest_depth;
    for (int y = 0; y < out.depth.rows; ++y) {
      for (int x = 0; x < out.depth.cols; ++x) {
        if (out.mask.at<uint8_t>(y, x) && interpolated_coverage.at<float>(y, x) > 0.9999f) {
          out.depth.at<float>(y, x) = 1.0f / interpolated_inverse.at<float>(y, x);
        }
      }
    }
    out.depth.setTo(0, out.mask == 0);
    return out;
  }

 private:
  void MakeCurrent() {
    if (!OSMesaMakeCurrent(context_, dummy_.data(), GL_UNSIGNED_BYTE, 4, 4)) {
      ThrowError("OSMesa could not make its context current.");
    }
  }

  void Upload() {
    const GLuint vs = CompileShader(GL_VERTEX_SHADER, kVertexShader);
    const GLuint fs = CompileShader(GL_FRAGMENT_SHADER, kFragmentShader);
    program_ = glCreateProgram();
    glAttachShader(program_, vs);
    glAttachShader(program_, fs);
    glLinkProgram(program_);
    glDeleteShader(vs);
    glDeleteShader(fs);
    GLint ok = 0;
    glGetProgramiv(program_, GL_LINK_STATUS, &ok);
    if (!ok) ThrowError("OSMesa could not link the shader program.");

    const TriangleMesh& mesh = scene_.mesh;
    const bool textured = mesh.HasTexture();
    std::vector<float> data;
    data.reserve(mesh.faces.size() * 3 * 11);
    for (size_t f = 0; f < mesh.faces.size(); ++f) {
      for (int c = 0; c < 3; ++c) {
        const int v = mesh.faces[f][c];
        const auto& p = mesh.vertices[v];
        const auto& n = mesh.normals[v];
        data.insert(data.end(), {p.x(), p.y(), p.z(), n.x(), n.y(), n.z()});
        if (textured) {
          const auto& t = mesh.texcoords[mesh.face_texcoords[f][c]];
          data.insert(data.end(), {t.x(), t.y()});
        } else {
          data.insert(data.end(), {0.f, 0.f});
        }
        Eigen::Vector3f bgr = options_.default_albedo;
        if (mesh.HasColors()) bgr = Eigen::Vector3f(mesh.colors[v].z(), mesh.colors[v].y(),
                                                    mesh.colors[v].x());
        data.insert(data.end(), {bgr.x(), bgr.y(), bgr.z()});
      }
    }
    vertex_count_ = static_cast<GLsizei>(mesh.faces.size() * 3);
    glGenVertexArrays(1, &vao_);
    glBindVertexArray(vao_);
    glGenBuffers(1, &vbo_);
    glBindBuffer(GL_ARRAY_BUFFER, vbo_);
    glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(data.size() * sizeof(float)),
                 data.data(), GL_STATIC_DRAW);
    const GLsizei stride = 11 * sizeof(float);
    const int offsets[] = {0, 3, 6, 8};
    const int sizes[] = {3, 3, 2, 3};
    for (int a = 0; a < 4; ++a) {
      glEnableVertexAttribArray(a);
      glVertexAttribPointer(a, sizes[a], GL_FLOAT, GL_FALSE, stride,
                            reinterpret_cast<void*>(offsets[a] * sizeof(float)));
    }
    if (textured) {
      // OpenGL's first texture row is t = 0, the bottom in OBJ's convention: upload flipped.
      cv::Mat flipped;
      cv::flip(mesh.texture, flipped, 0);
      if (!flipped.isContinuous()) flipped = flipped.clone();
      glGenTextures(1, &texture_);
      glBindTexture(GL_TEXTURE_2D, texture_);
      glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
      glTexImage2D(GL_TEXTURE_2D, 0, GL_RGB8, flipped.cols, flipped.rows, 0, GL_RGB,
                   GL_UNSIGNED_BYTE, flipped.data);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    }
  }

  RenderResult RenderPinhole(const Camera& camera, const Rigid3d& cam_from_world) {
    std::lock_guard<std::mutex> lock(GlMutex());
    MakeCurrent();
    const int w = camera.width, h = camera.height;
    GLuint fbo, color_tex, z_tex, depth_rb;
    glGenFramebuffers(1, &fbo);
    glBindFramebuffer(GL_FRAMEBUFFER, fbo);
    const auto make_target = [&](GLuint* tex, GLenum internal, GLenum format, GLenum attach) {
      glGenTextures(1, tex);
      glBindTexture(GL_TEXTURE_2D, *tex);
      glTexImage2D(GL_TEXTURE_2D, 0, internal, w, h, 0, format, GL_FLOAT, nullptr);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
      glFramebufferTexture2D(GL_FRAMEBUFFER, attach, GL_TEXTURE_2D, *tex, 0);
    };
    make_target(&color_tex, GL_RGBA32F, GL_RGBA, GL_COLOR_ATTACHMENT0);
    make_target(&z_tex, GL_R32F, GL_RED, GL_COLOR_ATTACHMENT1);
    glGenRenderbuffers(1, &depth_rb);
    glBindRenderbuffer(GL_RENDERBUFFER, depth_rb);
    glRenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT32F, w, h);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, depth_rb);
    const GLenum buffers[] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1};
    glDrawBuffers(2, buffers);
    if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE) {
      ThrowError("OSMesa could not create a ", w, "x", h, " float framebuffer.");
    }
    glViewport(0, 0, w, h);
    glClearColor(0, 0, 0, 0);
    glClearDepth(1.0);
    glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDisable(GL_CULL_FACE);

    // Near and far planes from the scene's extent seen from this camera.
    double z_near = 1e30, z_far = 0;
    for (const auto& v : scene_.mesh.vertices) {
      const double z = (cam_from_world * v.cast<double>()).z();
      z_near = std::min(z_near, z);
      z_far = std::max(z_far, z);
    }
    z_far = std::max(z_far * 1.01, 1e-3);
    z_near = std::max(z_near * 0.99, z_far * 1e-4);
    const Intrinsics k = camera.GetIntrinsics();
    // Pixel u = fx X/Z + cx with pixel centres at +0.5 maps to NDC x = 2u/W - 1; image y
    // points down, NDC y up.
    Eigen::Matrix4f projection = Eigen::Matrix4f::Zero();
    projection(0, 0) = static_cast<float>(2 * k.fx / w);
    projection(0, 2) = static_cast<float>(2 * k.cx / w - 1);
    projection(1, 1) = static_cast<float>(-2 * k.fy / h);
    projection(1, 2) = static_cast<float>(-(2 * k.cy / h - 1));
    projection(2, 2) = static_cast<float>((z_far + z_near) / (z_far - z_near));
    projection(2, 3) = static_cast<float>(-2 * z_far * z_near / (z_far - z_near));
    projection(3, 2) = 1;
    Eigen::Matrix4f view = Eigen::Matrix4f::Identity();
    view.topRows<3>() = cam_from_world.ToMatrix().cast<float>();
    const Eigen::Vector3f center = cam_from_world.Inverse().translation.cast<float>();

    glUseProgram(program_);
    const auto loc = [&](const char* name) { return glGetUniformLocation(program_, name); };
    glUniformMatrix4fv(loc("u_cam_from_world"), 1, GL_FALSE, view.data());  // column-major
    glUniformMatrix4fv(loc("u_projection"), 1, GL_FALSE, projection.data());
    glUniform1i(loc("u_use_texture"), texture_ ? 1 : 0);
    glUniform1i(loc("u_unlit"), options_.unlit ? 1 : 0);
    glUniform3fv(loc("u_light"), 1, scene_.light_in_world.data());
    glUniform3fv(loc("u_camera_center"), 1, center.data());
    glUniform1f(loc("u_ambient"), static_cast<float>(options_.ambient));
    glUniform1f(loc("u_diffuse"), static_cast<float>(options_.diffuse));
    glUniform1i(loc("u_texture"), 0);
    glActiveTexture(GL_TEXTURE0);
    if (texture_) glBindTexture(GL_TEXTURE_2D, texture_);
    glBindVertexArray(vao_);
    glDrawArrays(GL_TRIANGLES, 0, vertex_count_);
    glFinish();

    cv::Mat rgba(h, w, CV_32FC4), z(h, w, CV_32F);
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    glReadBuffer(GL_COLOR_ATTACHMENT0);
    glReadPixels(0, 0, w, h, GL_RGBA, GL_FLOAT, rgba.data);
    glReadBuffer(GL_COLOR_ATTACHMENT1);
    glReadPixels(0, 0, w, h, GL_RED, GL_FLOAT, z.data);
    const GLenum error = glGetError();
    glDeleteFramebuffers(1, &fbo);
    glDeleteTextures(1, &color_tex);
    glDeleteTextures(1, &z_tex);
    glDeleteRenderbuffers(1, &depth_rb);
    if (error != GL_NO_ERROR) ThrowError("OSMesa rendering failed (OpenGL error ", error, ").");

    // OpenGL's rows run bottom to top.
    cv::flip(rgba, rgba, 0);
    cv::flip(z, z, 0);
    RenderResult out;
    cv::Mat channels[4];
    cv::split(rgba, channels);
    cv::merge(channels, 3, out.color);
    out.mask = channels[3] > 0.5f;
    out.depth = z;
    out.depth.setTo(0, out.mask == 0);
    return out;
  }

  RenderOptions options_;
  render_internal::Scene scene_;
  render_internal::PixelRayCache ray_cache_;
  OSMesaContext context_ = nullptr;
  std::array<unsigned char, 64> dummy_{};
  GLuint program_ = 0, vao_ = 0, vbo_ = 0, texture_ = 0;
  GLsizei vertex_count_ = 0;
};

}  // namespace

std::unique_ptr<Renderer> CreateOSMesaRenderer(const TriangleMesh& mesh,
                                               const RenderOptions& options) {
  return std::make_unique<OSMesaRenderer>(mesh, options);
}

}  // namespace facemvs
